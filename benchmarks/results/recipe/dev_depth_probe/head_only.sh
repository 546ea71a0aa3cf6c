# The translation head alone, 600 iterations at lr 1e-3 from the 120-minute release, with and without its box input.
set -e
export MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE
R=RUN_DIR; OUT=OUT
for box in true false; do
  yolopose train --data $R/data/train_synt $R/data/train_clutter $R/data/train_shift $R/data/train_wrist --out $OUT/box_$box \
    --config cpu --batch 32 --lr 1e-3 --lr-drop 1.0 --adam-eps 1e-12 --workers 0 --no-augment --seed 1 --cache-features \
    --feature-cache-dir $R/features --backbone-weights $R/backbone/efficientnet_lite0_imagenet.safetensors \
    --init-from $R/release/yolopose.safetensors --iters 600 --ckpt-every 200 --keep-checkpoints 3 --log-every 25 --no-progress \
    --train-only heads.translation \
    --set query_selection=true translation_anchor=\"box\" translation_box_input=$box loss.pose_warmup_iters=0 loss.pose_grad_to_decoder=0.1
  python benchmarks/experiments/pose_diagnosis.py --checkpoint $OUT/box_$box/checkpoints/iter_0000200 \
    $OUT/box_$box/checkpoints/iter_0000600 --data $R/data/dev --out $OUT/box_$box/diagnosis
  yolopose eval --data $R/data --split dev --checkpoint $OUT/box_$box/checkpoints/iter_0000600 --max-images 100 --batch 8
done
