# dev probe of the cpu recipe's all_terms phase: 110 of its 442 iterations from the pose phase's last checkpoint
set -e
R=RUN_DIR; OUT=OUT_DIR
D="$R/data/train_synt $R/data/train_clutter $R/data/train_shift $R/data/train_wrist"
common=(--config cpu --batch 32 --lr 2e-4 --lr-drop 0.75 --adam-eps 1e-12 --workers 0 --no-augment --seed 0 --cache-features
        --feature-cache-dir $R/features --backbone-weights $R/backbone/efficientnet_lite0_imagenet.safetensors
        --no-progress --ckpt-every 110 --log-every 10 --iters 442 --stop-at 110 --init-from $R/train/2_pose)
M='query_selection=true translation_anchor="box" loss.pose_warmup_iters=0'
yolopose train --data $D --out $OUT/warmup "${common[@]}" --lr-warmup 44 --set $M loss.pose_grad_to_decoder=0.1
yolopose eval --data $R/data --split dev --max-images 100 --checkpoint $OUT/warmup --out $OUT/dev_warmup --no-progress
yolopose train --data $D --out $OUT/grad0 "${common[@]}" --set $M loss.pose_grad_to_decoder=0
yolopose eval --data $R/data --split dev --max-images 100 --checkpoint $OUT/grad0 --out $OUT/dev_grad0 --no-progress
echo DONE
