set -e
R=RUN_DIR; OUT=OUT_DIR
D="$R/data/train_synt $R/data/train_clutter $R/data/train_shift $R/data/train_wrist"
common=(--config cpu --batch 32 --lr-drop 0.75 --adam-eps 1e-12 --workers 0 --no-augment --seed 0 --cache-features
        --feature-cache-dir $R/features --backbone-weights $R/backbone/efficientnet_lite0_imagenet.safetensors
        --no-progress --ckpt-every 110 --log-every 10 --iters 442 --stop-at 110 --init-from $R/train/2_pose)
M='query_selection=true translation_anchor="box" loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1'
while ! grep -q DONE LOG; do sleep 5; done
yolopose train --data $D --out $OUT/cr_lr2e-5 --lr 2e-5 "${common[@]}" --set $M
yolopose eval --data $R/data --split dev --max-images 100 --checkpoint $OUT/cr_lr2e-5 --out $OUT/dev_cr_lr2e-5 --no-progress
echo DONE
