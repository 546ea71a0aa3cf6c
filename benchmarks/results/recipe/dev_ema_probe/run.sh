set -e
export MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE
R=RUN_DIR; OUT=OUT
yolopose train --data $R/data/train_synt $R/data/train_clutter $R/data/train_shift $R/data/train_wrist --out $OUT/run \
  --config cpu --batch 32 --lr 1e-4 --lr-drop 1.0 --adam-eps 1e-12 --workers 0 --no-augment --seed 1 --cache-features \
  --feature-cache-dir $R/features --backbone-weights $R/backbone/efficientnet_lite0_imagenet.safetensors \
  --init-from $R/release/yolopose.safetensors --iters 300 --ckpt-every 150 --log-every 25 --no-progress --ema 0.995 \
  --set query_selection=true translation_anchor=\"box\" loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1
python benchmarks/experiments/ema_vs_trained.py --run $OUT/run --data $R/data --split dev --images 100 --out $OUT/ema_vs_trained.md
echo DONE
