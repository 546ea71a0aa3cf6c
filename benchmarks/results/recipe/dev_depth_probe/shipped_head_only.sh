set -e
export MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE
R=RUN_DIR; OUT=OUT
python -m yolopose.cli train --data $R/data/train_synt $R/data/train_clutter $R/data/train_shift $R/data/train_wrist --out $OUT/run \
  --config cpu --batch 32 --lr 1e-3 --lr-drop 1.0 --adam-eps 1e-12 --workers 0 --no-augment --seed 1 --cache-features \
  --feature-cache-dir $R/features --backbone-weights $R/backbone/efficientnet_lite0_imagenet.safetensors \
  --init-from assets/checkpoints/yolopose_cpu.safetensors --iters 600 --ckpt-every 200 --keep-checkpoints 3 --log-every 25 --no-progress \
  --train-only heads.translation \
  --set translation_box_input=true loss.cross_ratio=0 loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1
for i in 0000200 0000600; do
  python -m yolopose.cli eval --data $R/data --split dev --checkpoint $OUT/run/checkpoints/iter_$i --max-images 100 --batch 8 --no-progress --out $OUT/dev_$i | grep MEAN
done
python -m yolopose.cli eval --data $R/data --split dev --checkpoint assets/checkpoints/yolopose_cpu.safetensors --max-images 100 --batch 8 --no-progress --out $OUT/dev_shipped | grep MEAN
python benchmarks/experiments/pose_diagnosis.py --checkpoint $OUT/run/checkpoints/iter_0000600 assets/checkpoints/yolopose_cpu.safetensors --data $R/data/dev --out $OUT/diag | tail -2
python benchmarks/experiments/pose_diagnosis.py --checkpoint $OUT/run/checkpoints/iter_0000600 assets/checkpoints/yolopose_cpu.safetensors --data $R/data/train_wrist --out $OUT/diag_wrist | tail -2
echo DONE
