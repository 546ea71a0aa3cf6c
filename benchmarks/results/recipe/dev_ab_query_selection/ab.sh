# dev A/B: detection 424 its, then pose phase at pose_grad_to_decoder 0 with 5 % warm-up; dev after 679 and 935 total
set -e
R=RUN_DIR; OUT=AB_DIR
D="$R/data/train_synt $R/data/train_clutter $R/data/train_shift $R/data/train_wrist"
common=(--config cpu --batch 32 --lr 2e-4 --lr-drop 1.0 --workers 0 --no-augment --seed 0 --cache-features
        --feature-cache-dir $R/features --backbone-weights $R/backbone/efficientnet_lite0_imagenet.safetensors
        --no-progress --ckpt-every 255 --log-every 25)
yolopose train --data $D --out $OUT/1_detection --iters 424 "${common[@]}" \
  --set query_selection=true loss.keypoint_l1=0 loss.cross_ratio=0 loss.pose=0 loss.pose_warmup_iters=0
yolopose eval --data $R/data --split dev --max-images 100 --checkpoint $OUT/1_detection --out $OUT/dev_424 --no-progress
yolopose train --data $D --out $OUT/2_pose --iters 511 --stop-at 255 --adam-eps 1e-12 --lr-warmup 26 "${common[@]}" \
  --init-from $OUT/1_detection --set query_selection=true loss.cross_ratio=0 loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0
yolopose eval --data $R/data --split dev --max-images 100 --checkpoint $OUT/2_pose --out $OUT/dev_679 --no-progress
yolopose train --data $D --out $OUT/2_pose --iters 511 --adam-eps 1e-12 --lr-warmup 26 "${common[@]}" --resume \
  --set query_selection=true loss.cross_ratio=0 loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0
yolopose eval --data $R/data --split dev --max-images 100 --checkpoint $OUT/2_pose --out $OUT/dev_935 --no-progress
echo DONE
