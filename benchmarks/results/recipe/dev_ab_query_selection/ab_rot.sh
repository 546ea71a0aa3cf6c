# branch of ab.sh: the same pose phase from the query-selection detection phase, RotEst from pretrain-rotest
set -e
R=RUN_DIR; OUT=AB_DIR
D="$R/data/train_synt $R/data/train_clutter $R/data/train_shift $R/data/train_wrist"
common=(--config cpu --batch 32 --lr 2e-4 --lr-drop 1.0 --workers 0 --no-augment --seed 0 --cache-features
        --feature-cache-dir $R/features --backbone-weights $R/backbone/efficientnet_lite0_imagenet.safetensors
        --no-progress --ckpt-every 255 --log-every 25)
while [ ! -f $OUT/1_detection/checkpoints/iter_0000424/yolopose.safetensors ] || [ ! -f $OUT/rotest/rotest.safetensors ]; do sleep 20; done
sleep 30
yolopose train --data $D --out $OUT/2_pose_rot --iters 511 --stop-at 255 --adam-eps 1e-12 --lr-warmup 26 "${common[@]}" \
  --init-from $OUT/1_detection --rotest-weights $OUT/rotest/rotest.safetensors --set query_selection=true loss.cross_ratio=0 loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0
yolopose eval --data $R/data --split dev --max-images 100 --checkpoint $OUT/2_pose_rot --out $OUT/dev_rot_679 --no-progress
yolopose train --data $D --out $OUT/2_pose_rot --iters 511 --adam-eps 1e-12 --lr-warmup 26 "${common[@]}" --resume \
  --set query_selection=true loss.cross_ratio=0 loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0
yolopose eval --data $R/data --split dev --max-images 100 --checkpoint $OUT/2_pose_rot --out $OUT/dev_rot_935 --no-progress
echo DONE
