"""yolopose train: data order, augmentation, dataset items, loss falls, exact resume, torchrun.

Runs the ``small`` preset at a 72 x 96 input on a tiny BOP set rendered by the environment
(tests/yolopose_data.py).
"""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from yolopose_data import NETWORK_OVERRIDES, OBJ_IDS, tiny_dataset
from yolopose.cli import main
from yolopose.config import load_config
from yolopose.data.augment import AugmentConfig, PhotometricAugment
from yolopose.data.dataset import collate, open_datasets
from yolopose.engine.checkpoint import load
from yolopose.engine.distributed import init_world
from yolopose.engine.evaluate import evaluate
from yolopose.engine.options import EvalOptions
from yolopose.geometry.keypoints import ibb_keypoints_3d, project
from yolopose.models.backbone import ResNet
from yolopose.checkpoint_format import LATEST, checkpoints_dir, latest_checkpoint
from yolopose.engine.run_state import checkpoint_name, load_train_state, save_train_checkpoint
from yolopose.data.sampling import DrawSampler
from yolopose.engine.train import Trainer, TrainOptions, lr_factor, param_groups, setting_changes
from yolopose.models.model import YOLOPose

REPO = Path(__file__).resolve().parents[1]
OVERRIDES = NETWORK_OVERRIDES


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, ycb_root) -> Path:
    return tiny_dataset(tmp_path_factory)


def _train_args(data: Path, out: Path, iters: int, *extra: str) -> list[str]:
    """``yolopose train`` arguments in fp32: bf16 rounding differs between CPUs (AMX, AVX-512 BF16),
    and the smoke run's 8 noisy steps leave no margin for it."""
    return ["train", "--data", str(data / "train"), "--config", "small", "--set", *OVERRIDES, "--out", str(out),
            "--iters", str(iters), "--batch", "2", "--precision", "fp32", "--no-progress", *extra]


def _log(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


# --- data order -----------------------------------------------------------------------------

def _take(sampler: DrawSampler, n: int) -> list[tuple[int, int]]:
    it = iter(sampler)
    return [next(it) for _ in range(n)]


def test_draw_order_is_a_function_of_seed_and_iteration():
    straight = _take(DrawSampler(7, 3, seed=5), 3 * 10)
    resumed = _take(DrawSampler(7, 3, seed=5, start_iteration=4), 3 * 6)
    assert resumed == straight[12:]
    assert _take(DrawSampler(7, 3, seed=6), 30) != straight
    for epoch in range(3):  # every epoch is a permutation of the samples
        assert sorted(i for i, _ in straight[7 * epoch: 7 * epoch + 7]) == list(range(7))
    assert len({s for _, s in straight}) == len(straight)  # one augmentation seed per draw


def test_ranks_split_each_global_batch_without_overlap():
    single = _take(DrawSampler(10, 4, seed=1), 4 * 5)
    ranks = [_take(DrawSampler(10, 2, seed=1, rank=r, world_size=2), 2 * 5) for r in range(2)]
    for it in range(5):  # iteration it: rank 0 takes draws 4it..4it+1, rank 1 takes 4it+2..4it+3
        assert ranks[0][2 * it: 2 * it + 2] + ranks[1][2 * it: 2 * it + 2] == single[4 * it: 4 * it + 4]


def test_sampler_rejects_bad_settings():
    with pytest.raises(ValueError, match="empty"):
        DrawSampler(0, 2, seed=0)
    with pytest.raises(ValueError, match="rank"):
        DrawSampler(5, 2, seed=0, rank=2, world_size=2)


# --- augmentation and dataset ---------------------------------------------------------------

def test_photometric_augment_is_seeded_and_changes_only_colours():
    image = np.random.default_rng(0).random((24, 32, 3), dtype=np.float32)
    aug = PhotometricAugment()
    a, b = aug(image, np.random.default_rng(3)), aug(image, np.random.default_rng(3))
    c = aug(image, np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    assert a.dtype == np.float32 and a.shape == image.shape and a.min() >= 0 and a.max() <= 1
    neutral = PhotometricAugment(AugmentConfig(brightness=0, contrast=0, saturation=0, hue=0, blur_prob=0, noise_prob=0))
    np.testing.assert_allclose(neutral(image, np.random.default_rng(0)), image, atol=1e-5)
    with pytest.raises(ValueError, match="brightness"):
        AugmentConfig(brightness=1.5)



def test_hue_shift_wraps_like_a_modulo_and_noise_follows_the_generator():
    import cv2

    from yolopose.data.augment import _shift_hue, gaussian_noise

    image = np.random.default_rng(0).random((24, 32, 3), dtype=np.float32)
    for shift in (-0.5, -0.2, 0.0, 0.03, 0.5):
        hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
        hsv[..., 0] = np.mod(hsv[..., 0] + 360.0 * shift, 360.0)
        np.testing.assert_allclose(_shift_hue(image, shift), cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), atol=1e-5)
    a, b = gaussian_noise((240, 320, 3), np.random.default_rng(1)), gaussian_noise((240, 320, 3), np.random.default_rng(1))
    assert a.dtype == np.float32 and a.shape == (240, 320, 3) and np.array_equal(a, b)
    assert not np.array_equal(a, gaussian_noise((240, 320, 3), np.random.default_rng(2)))
    assert abs(a.mean()) < 0.01 and a.std() == pytest.approx(1.0, abs=0.01)

def test_augmenting_after_the_resize_matches_augmenting_before_it():
    """Training augments at the network's size; blur and noise scale with the resize (yolopose.data.augment)."""
    import cv2

    rng = np.random.default_rng(1)
    image = cv2.GaussianBlur(rng.random((96, 128, 3), dtype=np.float32), (0, 0), 3.0)  # smooth: no aliasing
    down = lambda x: cv2.resize(x, (64, 48), interpolation=cv2.INTER_AREA)
    jitter = PhotometricAugment(AugmentConfig(blur_prob=0, noise_prob=0))
    before, after = down(jitter(image, np.random.default_rng(5))), jitter(down(image), np.random.default_rng(5), 0.5)
    assert np.abs(before - after).max() < 0.01  # colour ops are per pixel: they commute with the resize
    noise = PhotometricAugment(AugmentConfig(brightness=0, contrast=0, saturation=0, hue=0, blur_prob=0,
                                             noise_prob=1, noise_std=(0.05, 0.05)))
    flat = np.full((96, 128, 3), 0.5, np.float32)
    std_before = down(noise(flat, np.random.default_rng(2))).std()
    std_after = noise(down(flat), np.random.default_rng(2), 0.5).std()
    assert std_after == pytest.approx(std_before, rel=0.1) and std_after == pytest.approx(0.025, rel=0.1)
    with pytest.raises(ValueError, match="pixel_scale"):
        noise(flat, np.random.default_rng(0), pixel_scale=2.0)


def test_dataset_items_match_the_annotations(tiny):
    config = load_config("small", OVERRIDES)
    ds = open_datasets([tiny / "train"], config, augment=True)
    assert len(ds) == 8 and ds.objects.obj_ids == list(OBJ_IDS)
    assert ds.class_names[12] == "024_bowl" and ds.objects.symmetric_ids >= {13}
    index = next(i for i, s in enumerate(ds.samples) if s.objects)
    image, target, meta = ds[index]
    assert image.shape == (72, 96, 3) and image.dtype == torch.uint8
    sample = ds.samples[index]
    o = sample.objects[0]
    H, W = meta["image_hw"]
    expected = project(ibb_keypoints_3d(ds.objects.extents[o.obj_id]), o.R, o.t, sample.K) / [W, H]
    np.testing.assert_allclose(target["keypoints"][0].numpy(), expected, atol=1e-5)
    assert target["labels"].tolist() == [x.obj_id - 1 for x in sample.objects]
    x, y, w, h = o.bbox_visib
    np.testing.assert_allclose(target["boxes"][0].numpy(), [(x + w / 2) / W, (y + h / 2) / H, w / W, h / H], atol=1e-6)
    same, other = ds[(index, 11)][0], ds[(index, 12)][0]
    assert torch.equal(same, ds[(index, 11)][0]) and not torch.equal(same, other)
    assert not torch.equal(same, image)  # keyed access augments, plain index does not
    images, targets, metas = collate([ds[0], ds[1]])
    assert images.shape == (2, 72, 96, 3) and images.dtype == torch.uint8 and len(targets) == 2 and len(metas) == 2



def test_target_batches_pickle_as_one_tensor_per_key_and_load_back_equal(tiny):
    import io
    import pickle

    from yolopose.data.dataset import TargetBatch

    def pickled_tensors(obj) -> tuple[bytes, int]:
        """Pickle ``obj``; also count the tensors pickled (each is a shared-memory segment from a worker)."""
        count, buffer = [0], io.BytesIO()

        class Counting(pickle.Pickler):
            def persistent_id(self, o):
                count[0] += isinstance(o, torch.Tensor)
                return None  # pickle it as usual

        Counting(buffer).dump(obj)
        return buffer.getvalue(), count[0]

    ds = open_datasets([tiny / "train"], load_config("small", OVERRIDES))
    empty = {k: v[:0] for k, v in ds[0][1].items()}  # an image without objects
    targets = [ds[0][1], empty, ds[1][1]]
    data, tensors = pickled_tensors(TargetBatch(targets))
    assert tensors == len(targets[0]) and pickled_tensors(list(targets))[1] == 3 * len(targets[0])
    loaded = pickle.loads(data)
    assert isinstance(loaded, TargetBatch) and len(loaded) == 3
    for got, want in zip(loaded, targets):
        assert got.keys() == want.keys() and all(torch.equal(got[k], want[k]) for k in want)
    assert pickle.loads(pickle.dumps(TargetBatch())) == []


class _WorkerSettings(torch.utils.data.Dataset):
    """Reports the niceness and the OpenCV thread count of the process that loads it."""

    def __len__(self) -> int:
        return 2

    def __getitem__(self, i):
        import os

        import cv2

        return torch.tensor([os.nice(0), cv2.getNumThreads()])


def test_cpu_training_workers_run_niced_with_one_opencv_thread(tiny, tmp_path):
    import os

    threads, own_nice = cv2.getNumThreads(), os.nice(0)
    cv2.setNumThreads(2)  # a parallel OpenCV call first: a forked worker would inherit its pool and hang
    cv2.GaussianBlur(np.zeros((1000, 1000, 3), np.uint8), (31, 31), 0)
    cv2.setNumThreads(threads)

    options = TrainOptions(data=[tiny / "train"], out=tmp_path / "run", config=load_config("small", OVERRIDES), workers=1, batch=2)
    loader = Trainer(options, init_world("cpu")).loader()
    assert loader.num_workers == 1
    settings = torch.utils.data.DataLoader(_WorkerSettings(), batch_size=2, num_workers=1, worker_init_fn=loader.worker_init_fn,
                                           multiprocessing_context=loader.multiprocessing_context)
    nice, threads = next(iter(settings))[0].tolist()
    assert nice == 19 and threads == 1
    assert os.nice(0) == own_nice  # the training process itself is untouched

def test_dataset_refuses_objects_without_models(tiny, tmp_path):
    root = tmp_path / "partial"
    shutil.copytree(tiny, root)
    info_path = root / "models" / "models_info.json"
    info = json.loads(info_path.read_text())
    del info["5"]
    info_path.write_text(json.dumps(info))
    with pytest.raises(ValueError, match=r"obj_ids \[5\].*no model"):
        open_datasets([root / "train"], load_config("small", OVERRIDES))


# --- schedule and checkpoints ---------------------------------------------------------------

def test_schedule_drops_lr_tenfold_at_81_percent_and_backbone_gets_its_own_lr(tmp_path):
    options = TrainOptions(data=[tmp_path], out=tmp_path, config=load_config("small", OVERRIDES), iters=335_000)
    assert options.lr_drop_iteration == 271_000
    assert lr_factor(options, 270_999) == 1.0 and lr_factor(options, 271_000) == pytest.approx(0.1)
    warm = TrainOptions(data=[tmp_path], out=tmp_path, config=options.config, iters=1000, lr_warmup_iters=100)
    assert [lr_factor(warm, i) for i in (0, 49, 99, 100, 808, 809)] == pytest.approx([0.01, 0.5, 1.0, 1.0, 1.0, 0.1])
    assert warm.resume_key()["lr_warmup_iters"] == 100 and "lr_warmup_iters" not in options.resume_key()
    with pytest.raises(ValueError, match="--lr-warmup must be in 0..--iters"):
        TrainOptions(data=[tmp_path], out=tmp_path, config=options.config, iters=10, lr_warmup_iters=11).validate()
    model = YOLOPose(options.config)
    assert [g["lr"] for g in param_groups(model, options)] == [2e-4, 2e-4]  # backbone from scratch
    options.backbone_weights = tmp_path / "resnet18.pth"
    groups = param_groups(model, options)
    assert [g["lr"] for g in groups] == [2e-4, 1e-5]  # pretrained backbone: DETR's 1e-5
    trainable = {n: id(p) for n, p in model.named_parameters() if p.requires_grad}
    backbone = {i for n, i in trainable.items() if n.startswith("backbone.")}
    assert backbone and {id(p) for p in groups[1]["params"]} == backbone
    assert {id(p) for p in groups[0]["params"]} == set(trainable.values()) - backbone


def test_backbone_weights_are_loaded_and_get_the_pretrained_lr(tiny, tmp_path):
    config = load_config("small", OVERRIDES)
    torch.manual_seed(123)
    source = ResNet(config.backbone, config.backbone_norm).state_dict()
    weights = tmp_path / "resnet18.pth"
    torch.save({**source, "fc.weight": torch.zeros(1000, 512), "fc.bias": torch.zeros(1000)}, weights)
    options = TrainOptions(data=[tiny / "train"], out=tmp_path / "run", config=config, backbone_weights=weights)
    trainer = Trainer(options, init_world("cpu"))
    for k, v in source.items():
        torch.testing.assert_close(trainer.model.backbone.state_dict()[k], v, msg=k)
    assert [g["lr"] for g in trainer.optimizer.param_groups] == [2e-4, 1e-5]


def test_adam_eps_reaches_the_optimiser_and_old_run_folders_still_resume(tiny, tmp_path):
    config = load_config("small", OVERRIDES)
    options = TrainOptions(data=[tiny / "train"], out=tmp_path / "run", config=config, adam_eps=1e-12)
    trainer = Trainer(options, init_world("cpu"))
    assert {g["eps"] for g in trainer.optimizer.param_groups} == {1e-12}
    assert options.resume_key()["adam_eps"] == 1e-12
    default = TrainOptions(data=[tiny / "train"], out=tmp_path / "run", config=config)
    assert "adam_eps" not in default.resume_key()  # the key of run folders written before the option existed
    with pytest.raises(ValueError, match="--adam-eps must be > 0"):
        TrainOptions(data=[tiny / "train"], out=tmp_path / "run", config=config, adam_eps=0.0).validate()


def test_config_overrides_are_validated():
    assert load_config("small", ["image_size=[64,96]", "loss.aux_loss=false"]).loss.aux_loss is False
    with pytest.raises(ValueError, match="unknown config key"):
        load_config("small", ["imagesize=[64,96]"])
    with pytest.raises(ValueError, match="KEY=VALUE"):
        load_config("small", ["image_size"])


# --- training runs --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def trained(tiny, tmp_path_factory) -> Path:
    """8 seeded iterations with augmentation and one DataLoader worker."""
    out = tmp_path_factory.mktemp("runs") / "smoke"
    assert main(_train_args(tiny, out, 8, "--log-every", "1", "--ckpt-every", "4", "--workers", "1")) == 0
    return out


def test_training_loss_falls_and_run_folder_is_complete(trained):
    losses = [e["loss"] for e in _log(trained)]
    assert len(losses) == 8 and all(np.isfinite(losses))
    assert np.mean(losses[-3:]) < 0.75 * losses[0], losses
    assert latest_checkpoint(trained).name == "iter_0000008"
    assert sorted(p.name for p in (trained / "checkpoints").glob("iter_*")) == ["iter_0000004", "iter_0000008"]
    assert any((trained / "tensorboard").glob("events.out.tfevents.*"))
    state = load_train_state(latest_checkpoint(trained))
    assert state.iteration == 8 and state.rng_cpu.shape[0] == 1 and state.run["batch"] == 2
    run = json.loads((trained / "run.json").read_text())
    assert run["world_size"] == 1 and run["images"] == 8
    assert cv2.imread(str(trained / "loss.png")) is not None  # drawn at every checkpoint


def test_plot_losses_compares_runs_and_reports_missing_logs(trained, tmp_path, capsys):
    from yolopose.engine.loss_plot import _smooth

    np.testing.assert_allclose(_smooth(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])
    out = tmp_path / "cmp.png"
    assert main(["plot-losses", f"a={trained}", str(trained), "--out", str(out)]) == 0
    image = cv2.imread(str(out))
    assert image is not None and image.shape[1] > 3 * image.shape[0]  # one panel per term, side by side
    assert main(["plot-losses", str(tmp_path), "--out", str(out)]) == 2
    assert "log.jsonl not found" in capsys.readouterr().err


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_file(str(latest_checkpoint(run) / "yolopose.safetensors"))


def test_resume_continues_exactly(tiny, tmp_path):
    args = ("--ckpt-every", "2", "--workers", "1", "--log-every", "1")
    assert main(_train_args(tiny, tmp_path / "straight", 4, *args)) == 0
    assert main(_train_args(tiny, tmp_path / "split", 4, *args, "--stop-at", "2")) == 0
    assert latest_checkpoint(tmp_path / "split").name == "iter_0000002"
    assert main(_train_args(tiny, tmp_path / "split", 4, *args, "--resume")) == 0
    a, b = _weights(tmp_path / "straight"), _weights(tmp_path / "split")
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(b[k], a[k], rtol=1e-5, atol=1e-7, msg=k)
    assert [e["loss"] for e in _log(tmp_path / "split")] == pytest.approx([e["loss"] for e in _log(tmp_path / "straight")],
                                                                          rel=1e-5)


def test_a_run_past_its_deadline_stops_checkpointed_and_resumes_exactly(tiny, tmp_path):
    """``deadline``: the run stops after the iteration that ends past it (checkpointed, logged); the
    schedule is the planned one, so a resume ends where the run without a deadline does."""
    import time

    from yolopose.engine.train import train

    def options(out: Path, **extra) -> TrainOptions:
        return TrainOptions(data=[tiny / "train"], out=out, config=load_config("small", OVERRIDES), iters=3, batch=2,
                            precision="fp32", progress=False, workers=0, ckpt_every=3, log_every=3, **extra)

    train(options(tmp_path / "straight"))
    stopped = train(options(tmp_path / "late", deadline=time.time() - 1))  # already past: one iteration
    assert stopped.name == checkpoint_name(1) and [e["iteration"] for e in _log(tmp_path / "late")] == [1]
    train(options(tmp_path / "late", resume=True))
    a, b = _weights(tmp_path / "straight"), _weights(tmp_path / "late")
    for k in a:
        torch.testing.assert_close(b[k], a[k], rtol=1e-5, atol=1e-7, msg=k)
    assert train(options(tmp_path / "ahead", deadline=time.time() + 3600)).name == checkpoint_name(3)


def test_ema_decay_ramps_up_and_the_average_lerps_towards_the_weights():
    from yolopose.engine.ema import build_ema, ema_decay_at

    assert ema_decay_at(0.999, 0) == pytest.approx(0.1) and ema_decay_at(0.999, 10) == pytest.approx(11 / 20)
    assert ema_decay_at(0.999, 10**6) == 0.999
    layer = torch.nn.Linear(2, 1, bias=False)
    ema = build_ema(layer, 0.5)
    for value in (1.0, 3.0, 5.0):
        with torch.no_grad():
            layer.weight.fill_(value)
        ema.update_parameters(layer)
    # copy 1, then decay min(0.5, 2/11) and min(0.5, 3/12): 1 -> 1 + (9/11) * 2 -> that + 0.75 * (5 - that)
    second = 1.0 + (1 - 2 / 11) * 2.0
    torch.testing.assert_close(ema.module.weight, torch.full((1, 2), second + 0.75 * (5.0 - second)))
    with pytest.raises(ValueError, match="--ema decay must be in \\(0, 1\\)"):
        build_ema(layer, 1.0)


def test_ema_run_checkpoints_the_average_trains_as_without_it_and_resumes_exactly(tiny, tmp_path, capsys):
    args = ("--ckpt-every", "2", "--workers", "0", "--log-every", "1", "--no-augment")
    assert main(_train_args(tiny, tmp_path / "plain", 4, *args)) == 0
    assert main(_train_args(tiny, tmp_path / "ema", 4, *args, "--ema", "0.9")) == 0
    assert main(_train_args(tiny, tmp_path / "split", 4, *args, "--ema", "0.9", "--stop-at", "2")) == 0
    assert main(_train_args(tiny, tmp_path / "split", 4, *args, "--ema", "0.9", "--resume")) == 0
    plain, average = _weights(tmp_path / "plain"), _weights(tmp_path / "ema")
    state = load_train_state(latest_checkpoint(tmp_path / "ema"))
    assert state.ema["updates"] == 4 and state.run["ema_decay"] == 0.9
    trained_weights = state.ema["training_weights"]
    for k in plain:  # the average does not change what is trained
        torch.testing.assert_close(trained_weights[k], plain[k], rtol=1e-5, atol=1e-7, msg=k)
    moved = [k for k in plain if not torch.equal(average[k], plain[k])]
    assert any(k.startswith("heads.") for k in moved), "the checkpoint's model is not the average"
    resumed = _weights(tmp_path / "split")
    for k in average:
        torch.testing.assert_close(resumed[k], average[k], rtol=1e-5, atol=1e-7, msg=k)
    # benchmarks/experiments/ema_vs_trained.py scores both weights of each kept checkpoint
    spec = importlib.util.spec_from_file_location("ema_vs_trained", REPO / "benchmarks/experiments/ema_vs_trained.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main(["--run", str(tmp_path / "ema"), "--data", str(tiny), "--split", "test", "--images", "2",
                        "--out", str(tmp_path / "ab.md")]) == 0
    table = (tmp_path / "ab.md").read_text().splitlines()
    assert table[0] == "`--ema 0.9` run, first 2 `test` images"
    assert [line.split(" | ")[:2] for line in table[4:]] == [["| 2", "average"], ["| 2", "trained"],
                                                             ["| 4", "average"], ["| 4", "trained"]]
    with pytest.raises(SystemExit, match="holds no weight average"):
        script.trained_copy(latest_checkpoint(tmp_path / "plain"), tmp_path / "copy")
    capsys.readouterr()
    assert main(_train_args(tiny, tmp_path / "ema", 4, *args, "--resume")) == 2  # without --ema: refused
    assert "keeps a weight average (--ema 0.9); resume with the same --ema" in capsys.readouterr().err
    assert main(_train_args(tiny, tmp_path / "ema", 4, *args, "--ema", "1.5")) == 2


def test_train_only_trains_the_named_parameters_alone_and_resumes_only_with_them(tiny, trained, tmp_path, capsys):
    args = ("--workers", "0", "--init-from", str(latest_checkpoint(trained)), "--ckpt-every", "1")
    assert main(_train_args(tiny, tmp_path / "head", 2, *args, "--train-only", "heads.translation_head")) == 0
    start, after = _weights(trained), _weights(tmp_path / "head")
    moved = {k for k in start if not torch.equal(start[k], after[k])}
    assert moved and all(k.startswith("heads.translation_head.") for k in moved)
    capsys.readouterr()
    resume = _train_args(tiny, tmp_path / "head", 3, "--workers", "0", "--resume")
    assert main(resume) == 2  # without --train-only: refused, naming the flag
    assert "train_only (--train-only): ['heads.translation_head'] in the run, [] now" in capsys.readouterr().err
    assert main(_train_args(tiny, tmp_path / "typo", 1, *args, "--train-only", "heads.translation_haed")) == 2
    assert "'heads.translation_haed' names no trainable parameter" in capsys.readouterr().err


def test_depth_probe_fits_and_swaps_the_depth_code(tiny, trained, tmp_path):
    """benchmarks/experiments/depth_probe.py: the table's rows, and its swap really replaces the depth."""
    spec = importlib.util.spec_from_file_location("depth_probe", REPO / "benchmarks/experiments/depth_probe.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    data = tmp_path / "data"
    data.mkdir()
    for name, target in (("models", "models"), ("train_synt", "train"), ("dev", "test")):
        (data / name).symlink_to(tiny / target)
    out = tmp_path / "probe"
    assert script.main(["--checkpoint", str(trained), "--data", str(data), "--train-images", "4", "--dev-images", "2",
                        "--steps", "5", "--swap-images", "2", "--out", str(out)]) == 0
    result = json.loads((out / "depth_probe.json").read_text())
    assert list(result["dev"]) == ["head", "constant", "box", "hs", "hs+box"]
    assert set(result["swap"]) == {"head", "box probe"} and result["dev_objects"] > 0
    model = YOLOPose.from_pretrained(latest_checkpoint(trained)).eval()
    rows = script.matched_queries(model, data / "dev", 2)
    probe = script.DepthProbe.fit(script.probe_input(rows, "box"), rows["z"], steps=3)
    image = torch.zeros(1, 3, *model.config.image_size)
    with torch.no_grad():
        plain = model(image)
        handle = model.register_forward_hook(script.depth_hook(probe))
        swapped = model(image)
        handle.remove()
    torch.testing.assert_close(swapped["pred_translation"][..., 2], probe(plain["pred_boxes"].float()))
    torch.testing.assert_close(swapped["pred_translation"][..., :2], plain["pred_translation"][..., :2])
    calls = []
    evaluate(EvalOptions(data=data, split="dev", checkpoint=trained, max_images=2, out=tmp_path / "hooked", runtime="torch",
                         progress=False), network_hook=lambda module, inputs, out: calls.append(len(out)))
    assert calls  # the evaluation's network ran the hook
    with pytest.raises(ValueError, match="network hook runs on the torch network"):
        evaluate(EvalOptions(data=data, split="dev", checkpoint=trained, out=tmp_path / "ov", runtime="openvino"),
                 network_hook=lambda module, inputs, out: None)
    with pytest.raises(SystemExit):
        script.main(["--checkpoint", str(trained), "--data", str(tiny), "--out", str(out)])  # no train_synt / dev


def test_matched_batches_match_every_annotation_and_pose_diagnosis_scores_them(tiny, trained, tmp_path):
    """yolopose.engine.matched (one query per annotated object), and the diagnosis script built on it."""
    from yolopose.data.dataset import open_datasets
    from yolopose.engine.matched import matched_batches, spread_indices

    assert spread_indices(10, 4) == [0, 2, 4, 6] and spread_indices(3, 5) == [0, 1, 2]
    with pytest.raises(ValueError, match="at least one image"):
        spread_indices(3, 0)
    model = YOLOPose.from_pretrained(latest_checkpoint(trained)).eval()
    data = open_datasets([tiny / "test"], model.config)
    batches = list(matched_batches(model, data, 3, batch=2, progress=False))
    assert [len(b.targets) for b in batches] == [2, 1]
    annotated = sum(len(t["labels"]) for b in batches for t in b.targets)
    pairs = [(k, *p) for k, b in enumerate(batches) for p in b.pairs()]  # (batch, image, query, object)
    assert len(pairs) == annotated > 0
    assert len({p[:3] for p in pairs}) == len({(k, b, j) for k, b, _, j in pairs}) == annotated  # one query an object
    spec = importlib.util.spec_from_file_location("pose_diagnosis", REPO / "benchmarks/experiments/pose_diagnosis.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out = tmp_path / "diagnosis"
    assert script.main(["--checkpoint", str(latest_checkpoint(trained)), "--data", str(tiny / "test"), "--images", "3",
                        "--out", str(out)]) == 0
    result = json.loads((out / "pose_diagnosis.json").read_text())[0]
    assert result["images"] == 3 and result["objects"] == annotated
    assert 0.0 <= result["top_is_matched"] <= 1.0 and result["keypoint_px"] > 0 and len(result["t_code"]) == 3
    assert "| checkpoint |" in (out / "pose_diagnosis.md").read_text()


def test_resume_accepts_run_folders_older_than_a_config_field(tiny, trained, tmp_path):
    """A run saved before a config field existed (its stored config lacks it) resumes when the
    field keeps its default; the defaults are what the older code did."""
    run = tmp_path / "old"
    shutil.copytree(trained, run)
    state_file = latest_checkpoint(run) / "train_state.pt"
    state = torch.load(state_file, weights_only=True)
    for key in ("keypoint_anchor", "keypoint_box_features"):
        del state["run"]["config"][key]
    torch.save(state, state_file)
    assert main(_train_args(tiny, run, 8, "--log-every", "1", "--ckpt-every", "4", "--workers", "1", "--stop-at", "8",
                            "--resume")) == 0


def test_resume_refuses_other_settings_and_fresh_runs_refuse_old_folders(tiny, trained, capsys):
    assert main(_train_args(tiny, trained, 8, "--batch", "3", "--resume")) == 2
    assert "1 setting(s) differ from the run's: batch (--batch): 2 in the run, 3 now" in capsys.readouterr().err
    args = _train_args(tiny, trained, 8, "--resume")
    args.insert(args.index("--set") + 1, "dim_feedforward=256")
    assert main(args) == 2
    err = capsys.readouterr().err
    # only the differing config key, not the whole config, and how to go on
    assert "1 setting(s) differ from the run's: config.dim_feedforward (--set dim_feedforward): 512 in the run, 256 now" in err
    assert "d_model" not in err and "rotest_hidden" not in err
    assert f"train into a new --out; --init-from {trained} starts that new run from these weights" in err
    assert main(_train_args(tiny, trained, 8)) == 2
    assert "--resume" in capsys.readouterr().err


def test_setting_changes_name_the_differing_leaves():
    stored = {"lr": 2e-4, "config": {"d_model": 256, "loss": {"ce": 1.0, "pose": 0.02}}, "data": ["train"]}
    now = {"lr": 2e-4, "config": {"d_model": 128, "loss": {"ce": 2.0, "pose": 0.02}}, "data": ["train"], "images": 8}
    changes = setting_changes(stored, now)
    assert [(k, a, b) for k, a, b in changes if k != "images"] == [("config.d_model", 256, 128), ("config.loss.ce", 1.0, 2.0)]
    assert changes[-1][0] == "images" and repr(changes[-1][1]) == "(not recorded)"


def test_interrupted_checkpoint_write_leaves_the_previous_one(trained, tmp_path):
    run = tmp_path / "copy"
    shutil.copytree(trained, run)
    (run / "checkpoints" / ".tmp_iter_0000012_999").mkdir()  # what a crash mid-write leaves
    assert latest_checkpoint(run).name == "iter_0000008"
    ckpt = load(latest_checkpoint(run))
    state = load_train_state(latest_checkpoint(run))
    with pytest.raises(FileExistsError, match="already exists"):
        save_train_checkpoint(run, ckpt.model, ckpt.config, ckpt.class_names, ckpt.models_hash, state, {}, keep=2)


def _torchrun(tiny: Path, out: Path, *extra: str) -> None:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m", "yolopose.cli",
           *_train_args(tiny, out, 2, "--ckpt-every", "1", "--workers", "0", "--log-every", "1", "--batch", "1", *extra)]
    proc = subprocess.run(cmd, cwd=REPO, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_torchrun_two_process_gloo_training_resumes_exactly(tiny, tmp_path):
    _torchrun(tiny, tmp_path / "straight")
    run = json.loads((tmp_path / "straight" / "run.json").read_text())
    assert run["world_size"] == 2
    state = load_train_state(latest_checkpoint(tmp_path / "straight"))
    assert state.iteration == 2 and state.rng_cpu.shape[0] == 2
    assert not torch.equal(state.rng_cpu[0], state.rng_cpu[1])  # each rank has its own dropout stream
    assert len(_log(tmp_path / "straight")) == 2
    split = tmp_path / "split"  # the straight run as a crash after iteration 1 would have left it
    shutil.copytree(tmp_path / "straight", split)
    shutil.rmtree(checkpoints_dir(split) / checkpoint_name(2))
    (checkpoints_dir(split) / LATEST).write_text(checkpoint_name(1) + "\n")
    _torchrun(tiny, split, "--resume")  # every rank restores its own RNG state
    a, b = _weights(tmp_path / "straight"), _weights(tmp_path / "split")
    for k in a:
        torch.testing.assert_close(b[k], a[k], rtol=1e-5, atol=1e-7, msg=k)


def test_optimizer_states_take_their_parameters_layout():
    """Fused AdamW pairs elements by memory position: states are re-laid out like channels-last weights."""
    from yolopose.engine.train import match_state_layout

    torch.manual_seed(0)
    w, g = torch.randn(8, 4, 3, 3), torch.randn(8, 4, 3, 3)
    reference = torch.nn.Parameter(w.clone())
    ref_opt = torch.optim.AdamW([reference], lr=0.1, fused=True)
    reference.grad = g.clone()
    ref_opt.step()
    state = copy.deepcopy(ref_opt.state_dict())  # standard (NCHW) layout, as read back from a checkpoint
    param = torch.nn.Parameter(reference.detach().clone().contiguous(memory_format=torch.channels_last))
    opt = torch.optim.AdamW([param], lr=0.1, fused=True)
    opt.load_state_dict(state)
    match_state_layout(opt)
    assert opt.state[param]["exp_avg"].is_contiguous(memory_format=torch.channels_last)
    reference.grad, param.grad = g.clone(), g.clone().contiguous(memory_format=torch.channels_last)
    ref_opt.step()
    opt.step()
    torch.testing.assert_close(param.detach().contiguous(), reference.detach(), rtol=0, atol=1e-6)


def test_bf16_training_tracks_fp32(tiny, tmp_path):
    """Six seeded iterations in each precision: the bf16 loss curve stays within 5 % of fp32's.

    Without the cross-ratio term: on an untrained network its value (ratios of near-zero
    distances) swings by orders of magnitude between iterations and hides everything else.
    """
    curves = {}
    for precision in ("fp32", "bf16"):
        out = tmp_path / precision
        args = ["train", "--data", str(tiny / "train"), "--config", "small", "--set", *OVERRIDES, "loss.cross_ratio=0",
                "--out", str(out), "--iters", "6", "--batch", "2", "--no-progress", "--log-every", "1", "--no-augment",
                "--precision", precision]
        assert main(args) == 0
        curves[precision] = np.array([e["loss"] for e in _log(out)])
    assert not np.array_equal(curves["bf16"], curves["fp32"])  # the precisions did differ
    np.testing.assert_allclose(curves["bf16"], curves["fp32"], rtol=0.05)
