"""Settings of ``yolopose train``, ``eval``, ``pretrain-backbone`` and ``quantize``, and their defaults.

The command line (:mod:`yolopose.cli`) takes its flags' defaults from these dataclasses, so each
default is written once; the module does not import torch, so ``yolopose <command> --help`` runs
without loading it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from yolopose.config import DEFAULT_NUM_CLASSES, YOLOPoseConfig
from yolopose.precision import resolve_precision

PAPER_LR_DROP = 271_000 / 335_000  # the paper drops the lr after 271K of 335K iterations
ADAM_EPS = 1e-8  # torch.optim.AdamW's default
PRETRAINED_BACKBONE_LR = 1e-5  # DETR's backbone lr, for a pretrained backbone
#: ``yolopose eval`` keeps every detection: the protocol scores the best detection of each
#: annotated object's class whatever its score, and the AUCs integrate over all of them; a
#: threshold would turn low-scoring correct detections into misses.
EVAL_SCORE_THRESHOLD = 0.0


def check_ema_decay(decay: float, name: str) -> None:
    """ValueError naming ``name`` unless ``decay`` is a weight-average decay in (0, 1) or 0 (none)."""
    if not (decay == 0.0 or 0.0 < decay < 1.0):
        raise ValueError(f"{name} must be in (0, 1) (e.g. 0.999), or 0 for none; got {decay}")


@dataclass
class TrainOptions:
    """Settings of one training run (the ``yolopose train`` flags).

    Attributes:
        data: BOP split folders (e.g. ``ycbv/train_real``) whose images are mixed.
        out: run folder (checkpoints, tensorboard, ``run.json``, ``log.jsonl``, ``loss.png``).
        iters: total iterations of the schedule.
        batch: images per process and iteration (default 32, the paper's batch in one process).
        lr_backbone: backbone lr; None = 1e-5 with ``backbone_weights`` (DETR), else ``lr``.
        stop_at: stop the run after this iteration (checkpointed); the schedule stays
            that of ``iters``, so ``--resume`` later continues it. None = run to ``iters``.
        keep_checkpoints: newest checkpoints kept on disk.
        adam_eps: AdamW's epsilon. PyTorch's 1e-8 is large against gradients that clipping to
            ``clip_max_norm`` 0.1 has scaled down: the pose term (weight 0.02, metres) reaches
            RotEst's weights with gradients ~5e-10 after clipping, so at 1e-8 RotEst moves at ~1/20
            of the learning rate (measured on the ``cpu`` preset; docs/yolopose.md). 1e-12 lets
            Adam normalise them as intended.
        lr_warmup_iters: the learning rate ramps linearly from 1/N to its value over the first N
            iterations (0 = none, the paper). A run started from other weights (``init_from``, a
            recipe's later phase) begins with a fresh AdamW, whose first steps move every weight
            by about the learning rate whatever its gradient; the ramp keeps them from undoing
            what the weights had learnt.
        log_every: iterations between tensorboard / ``log.jsonl`` entries.
        precision: forward precision, ``auto``/``fp32``/``bf16`` (:mod:`yolopose.precision`).
        cache_features: compute the frozen backbone's maps once per image (:mod:`yolopose.data.feature_cache`).
        feature_cache_dir: where those maps are stored (None: ``<user cache>/yolopose/features``).
        init_from: a model checkpoint whose weights start the run (weights only: a new schedule,
            e.g. from the committed release file on a machine that lost the run folder). With
            ``backbone_weights`` too, the backbone comes from that file (e.g. the exact fp32
            ImageNet weights of a frozen backbone instead of a release file's fp16-rounded copy,
            so the feature cache computed for them is reused).
        rotest_weights: a ``yolopose pretrain-rotest`` file that RotEst starts from (after
            ``init_from``: the file wins for RotEst); a new run only, ``--resume`` keeps the run's own.
        ema_decay: keep an exponential moving average of the weights with this decay (ramped up
            over the first steps, :mod:`yolopose.engine.ema`) and write it as the checkpoints'
            model; 0 = none (the paper).
        train_only: parameter-name prefixes (e.g. ``heads.translation``); when given, only the
            parameters whose names start with one of them train, the rest keep their weights and
            get no gradients (a phase that fits one head on the trained network). Empty = all.
        deadline: a ``time.time()`` after which the run stops at the end of the current iteration
            and checkpoints (e.g. where a recipe's budget ends); the schedule stays that of
            ``iters``, as with ``stop_at``. None = none.
    """

    data: list[Path]
    out: Path
    config: YOLOPoseConfig
    iters: int = 10_000
    batch: int = 32
    lr: float = 2e-4
    lr_backbone: float | None = None
    weight_decay: float = 1e-4
    adam_eps: float = ADAM_EPS
    lr_drop_fraction: float = PAPER_LR_DROP
    lr_warmup_iters: int = 0
    clip_max_norm: float = 0.1
    workers: int = 2
    ckpt_every: int = 1000
    keep_checkpoints: int = 2
    resume: bool = False
    stop_at: int | None = None
    backbone_weights: Path | None = None
    device: str = "cpu"
    seed: int = 0
    augment: bool = True
    log_every: int = 10
    progress: bool = True
    precision: str = "auto"
    cache_features: bool = False
    feature_cache_dir: Path | None = None
    init_from: Path | None = None
    rotest_weights: Path | None = None
    ema_decay: float = 0.0
    train_only: tuple[str, ...] = ()
    deadline: float | None = None

    def validate(self) -> None:
        for name in ("iters", "batch", "ckpt_every", "keep_checkpoints", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.workers < 0:
            raise ValueError(f"--workers must be >= 0, got {self.workers}")
        if not self.adam_eps > 0:
            raise ValueError(f"--adam-eps must be > 0, got {self.adam_eps}")
        if not 0.0 < self.lr_drop_fraction <= 1.0:
            raise ValueError(f"lr_drop_fraction must be in (0, 1], got {self.lr_drop_fraction}")
        if not 0 <= self.lr_warmup_iters <= self.iters:
            raise ValueError(f"--lr-warmup must be in 0..--iters ({self.iters}), got {self.lr_warmup_iters}")
        if self.stop_at is not None and not 1 <= self.stop_at <= self.iters:
            raise ValueError(f"--stop-at must be in 1..--iters ({self.iters}), got {self.stop_at}")
        resolve_precision(self.precision, self.device)
        if self.cache_features and self.augment:
            raise ValueError("--cache-features stores each image's features once, so it needs --no-augment")
        if self.cache_features and not self.config.freeze_backbone:
            raise ValueError("--cache-features needs a frozen backbone: --set freeze_backbone=true (or the cpu preset)")
        if self.init_from is not None and self.resume:
            raise ValueError("--init-from starts a new run from a checkpoint's weights; --resume continues a run: give one")
        check_ema_decay(self.ema_decay, "--ema")
        if self.rotest_weights is not None and self.resume:
            raise ValueError("--rotest-weights starts a new run's RotEst; a resumed run keeps its own: drop one of them")

    @property
    def backbone_lr(self) -> float:
        """The backbone's learning rate after resolving the ``lr_backbone=None`` default."""
        if self.lr_backbone is not None:
            return self.lr_backbone
        return PRETRAINED_BACKBONE_LR if self.backbone_weights is not None else self.lr

    @property
    def lr_drop_iteration(self) -> int:
        """First iteration (0-based) trained with the dropped learning rate."""
        return round(self.lr_drop_fraction * self.iters)

    def resume_key(self) -> dict:
        """The settings a resumed run must share with the original one."""
        return {"iters": self.iters, "batch": self.batch, "lr": self.lr, "lr_backbone": self.backbone_lr,
                "weight_decay": self.weight_decay, "lr_drop_fraction": self.lr_drop_fraction,
                **({"adam_eps": self.adam_eps} if self.adam_eps != ADAM_EPS else {}),  # older run folders lack it
                **({"lr_warmup_iters": self.lr_warmup_iters} if self.lr_warmup_iters else {}),  # and this
                **({"ema_decay": self.ema_decay} if self.ema_decay else {}),  # and this
                **({"train_only": list(self.train_only)} if self.train_only else {}),  # and this
                "clip_max_norm": self.clip_max_norm, "seed": self.seed, "augment": self.augment,
                "precision": resolve_precision(self.precision, self.device), "cache_features": self.cache_features,
                "data": [Path(d).name for d in self.data], "config": self.config.to_dict()}


@dataclass
class EvalOptions:
    """Settings of ``yolopose eval`` (see the CLI help).

    ``out`` None = ``<checkpoint folder>/eval_<split>``; ``targets`` restricts the images to a
    target list (``"bop19"`` or a path to a BOP target JSON / YCB-Video ``keyframe.txt``).
    """

    data: Path
    checkpoint: Path  # any form of yolopose.checkpoint_format.resolve_checkpoint
    split: str = "test"
    out: Path | None = None
    visualize: int = 0
    device: str = "cpu"
    batch: int = 1
    score_threshold: float = EVAL_SCORE_THRESHOLD
    max_images: int | None = None
    targets: str | None = None
    progress: bool = True
    precision: str = "auto"
    runtime: str = "auto"


@dataclass
class PretrainOptions:
    """Settings of :func:`pretrain` (``yolopose pretrain-backbone``)."""

    data: list[Path]
    out: Path  # the .safetensors file written
    arch: str = "resnet18"
    norm: str = "batch"
    num_classes: int = DEFAULT_NUM_CLASSES
    iters: int = 3000
    batch: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    crop: int = 64
    val: list[Path] | None = None
    workers: int = 1
    seed: int = 0
    device: str = "cpu"
    progress: bool = True


@dataclass
class RotEstPretrainOptions:
    """Settings of :func:`yolopose.engine.rotest_pretrain.pretrain_rotest` (``yolopose pretrain-rotest``).

    Attributes:
        data: BOP split folders whose annotations train RotEst (no image is read).
        out: the .safetensors file written (and its .json record beside it).
        config: the network config whose RotEst sizes are trained (``rotest_*``, ``num_keypoints``).
        dev: a BOP split folder whose annotations give the curve (None: no curve).
        steps, batch, lr, weight_decay: AdamW steps of ``batch`` objects.
        max_noise, scale_jitter: the keypoint perturbation, units of the image size (module docstring).
        model_points: model points per object in the PLoss / SLoss.
        eval_every: steps between curve points.
        precision: ``auto``/``fp32``/``bf16`` (the hidden layers under bf16 autocast, as in training).
    """

    data: list[Path]
    out: Path
    config: YOLOPoseConfig
    dev: Path | None = None
    steps: int = 600
    batch: int = 512
    lr: float = 1e-3
    weight_decay: float = 1e-4
    max_noise: float = 0.04
    scale_jitter: float = 0.1
    model_points: int = 300
    eval_every: int = 100
    seed: int = 0
    precision: str = "auto"
    progress: bool = True

    def validate(self) -> None:
        for name in ("steps", "batch", "model_points", "eval_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"--lr must be > 0, got {self.lr}")
        if self.max_noise < 0 or self.scale_jitter < 0:
            raise ValueError(f"--max-noise and --scale-jitter must be >= 0, got {self.max_noise}, {self.scale_jitter}")
        if not self.data:
            raise ValueError("give at least one BOP split folder (--data)")


@dataclass
class QuantizeOptions:
    """Settings of :func:`yolopose.engine.quantize.quantize` (``yolopose quantize``).

    Attributes:
        checkpoint: the checkpoint whose OpenVINO IR is quantised (any form of ``resolve_checkpoint``).
        data: BOP dataset folder holding the calibration split.
        split: calibration split (the protocol's ``val``).
        images: the first N images of the split (None: all of them).
        out: prefix of the written files, ``<out>.int8.{xml,bin,json}`` (None: the checkpoint's
            prefix, where ``precision int8`` looks for them).
        float_modules: top-level modules of the network (``backbone``, ``transformer``, ``heads``,
            ``rotest`` ...) that stay in float (nncf ignored scope).
        float_depthwise: keep the depthwise (grouped) convolutions in float: on the shipped
            checkpoint int8 depthwise convolutions cost 0.8 AUC ADD(-S) on ``dev``, float ones 0.3
            (benchmarks/results/int8_quantization.md).
        fast_bias_correction: nncf's fast bias correction (False: the full one, many times slower
            to quantise and not better on the shipped checkpoint's ``dev`` AUCs).
    """

    checkpoint: Path
    data: Path
    split: str = "val"
    images: int | None = None
    out: Path | None = None
    float_modules: tuple[str, ...] = ()
    float_depthwise: bool = True
    fast_bias_correction: bool = True
    progress: bool = True
