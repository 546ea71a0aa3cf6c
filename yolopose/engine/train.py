"""``yolopose train``: iteration-based training of YOLOPose on BOP datasets.

Schedule (paper, Sec. Hyperparameters; DETR for what the paper leaves open):

* AdamW, lr 2e-4 for the transformer and heads, weight decay 1e-4 (DETR); the backbone
  trains at 1e-5 (DETR) when it starts from pretrained weights (``--backbone-weights``) and at
  the main lr when it starts from scratch, where 1e-5 would leave it nearly untrained;
* the learning rate drops 10x after ``lr_drop_fraction`` of the iterations (paper: 271K of
  335K, 0.809);
* gradient clipping at max-norm 0.1;
* batch 32 in the paper, the default: ``--batch`` is per process, so 8 processes x 4 reproduce it too.

The learning rate is a pure function of the iteration and the data order a pure function of
(seed, iteration) (:mod:`yolopose.data.sampling`), and checkpoints carry the optimiser and the
per-rank RNG state (:mod:`yolopose.engine.run_state`); a run resumed from iteration ``k`` therefore
continues exactly as if it had never stopped.

Distributed: under ``torchrun`` every process trains a DistributedDataParallel replica on its
own shard of each global batch (gloo on CPU, nccl on GPU). The forward pass runs under bfloat16
autocast where the device supports it natively (``--precision auto``: CUDA, and CPUs with AMX or
AVX-512 BF16); the heads, RotEst and the losses are computed in float32.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict
from functools import partial
from pathlib import Path

import cv2
import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from yolopose.checkpoint_format import latest_checkpoint
from yolopose.config import YOLOPoseConfig
from yolopose.data.dataset import PoseDataset, collate, open_datasets
from yolopose.data.feature_cache import CachedFeatureDataset, collate_features, load_or_compute
from yolopose.data.sampling import DrawSampler
from yolopose.data.workers import worker_context
from yolopose.engine.checkpoint import load as load_model_checkpoint
from yolopose.engine.distributed import World, all_gather_tensor, all_reduce_mean, barrier, init_world, shutdown
from yolopose.engine.ema import build_ema
from yolopose.engine.loss_plot import plot_losses
from yolopose.engine.options import ADAM_EPS, TrainOptions
from yolopose.engine.run_state import TRAIN_SECONDS_KEY, TrainState, load_train_state, save_train_checkpoint
from yolopose.imaging import normalise
from yolopose.losses.criterion import SetCriterion, pose_loss_scale
from yolopose.engine.rotest_pretrain import load_rotest_weights
from yolopose.models.backbone import load_backbone_weights
from yolopose.models.model import YOLOPose
from yolopose.precision import autocast, resolve_precision

LOGGED_TERMS = ("loss", "loss_ce", "loss_bbox", "loss_giou", "loss_keypoints", "loss_cross_ratio",
                "loss_rotation", "loss_translation", "loss_ce_enc", "loss_bbox_enc", "loss_giou_enc")  # _enc: with query selection
WORKER_NICE_CPU = 19  # DataLoader workers of a CPU training run: the lowest priority (init_worker)
#: Config fields that may differ under --init-from (Trainer._init_from): parts the checkpoint lacks start fresh.
INIT_FROM_OPTIONS = ("keypoint_anchor", "keypoint_box_features", "query_selection", "translation_anchor",
                     "translation_box_input")
#: config fields that choose which parameters train, not what the network computes: free under --init-from
TRAINING_CHOICES = ("freeze_backbone", "train_c5_stages")


class _NotRecorded:
    def __repr__(self) -> str:
        return "(not recorded)"


_MISSING = _NotRecorded()  # a resume_key() entry that an older run folder lacks
# resume_key() entries -> the command-line flag that sets them (config.* entries are --set KEY=VALUE)
RESUME_FLAGS = {"iters": "--iters", "batch": "--batch", "lr": "--lr", "lr_backbone": "--lr-backbone",
                "weight_decay": "--weight-decay", "adam_eps": "--adam-eps", "lr_drop_fraction": "--lr-drop",
                "clip_max_norm": "--clip", "seed": "--seed", "augment": "--no-augment", "precision": "--precision",
                "cache_features": "--cache-features", "data": "--data", "world_size": "the number of processes",
                "images": "the images in --data", "lr_warmup_iters": "--lr-warmup", "ema_decay": "--ema",
                "train_only": "--train-only"}


def setting_changes(stored: dict, now: dict, prefix: str = "") -> list[tuple[str, object, object]]:
    """(dotted key, stored value, current value) of every entry of ``now`` that ``stored`` lacks or holds
    otherwise; nested dicts are compared entry by entry."""
    changes = []
    for key in now:
        a, b = stored.get(key, _MISSING), now.get(key, _MISSING)
        if isinstance(a, dict) and isinstance(b, dict):
            changes += setting_changes(a, b, f"{prefix}{key}.")
        elif a != b:
            changes.append((prefix + key, a, b))
    return changes


def resume_refusal(folder: Path, out: Path, changes: list[tuple[str, object, object]]) -> str:
    """The error of a ``--resume`` whose settings differ from the run's: each difference, then how to go on."""
    def flag(key: str) -> str:
        return f"--set {key.removeprefix('config.')}" if key.startswith("config.") else RESUME_FLAGS.get(key, key)

    details = "; ".join(f"{key} ({flag(key)}): {a!r} in the run, {b!r} now" for key, a, b in changes)
    return (f"--resume from {folder}: {len(changes)} setting(s) differ from the run's: {details}. "
            "Resume with the run's values (its schedule and data order depend on them), or train into a new --out; "
            f"--init-from {out} starts that new run from these weights")


def lr_factor(options: TrainOptions, iteration: int) -> float:
    """Learning-rate multiplier of 0-based ``iteration``: (i + 1) / N over the first N =
    ``lr_warmup_iters`` iterations, then 1, and 0.1 from the drop on."""
    warmup = min(1.0, (iteration + 1) / options.lr_warmup_iters) if options.lr_warmup_iters else 1.0
    return warmup * (0.1 if iteration >= options.lr_drop_iteration else 1.0)


def param_groups(model: YOLOPose, options: TrainOptions) -> list[dict]:
    """Backbone parameters at ``options.backbone_lr``, the rest at ``lr`` (DETR); frozen ones left out."""
    backbone = [p for n, p in model.named_parameters() if n.startswith("backbone.") and p.requires_grad]
    rest = [p for n, p in model.named_parameters() if not n.startswith("backbone.") and p.requires_grad]
    return [{"params": rest, "lr": options.lr, "base_lr": options.lr},
            {"params": backbone, "lr": options.backbone_lr, "base_lr": options.backbone_lr}]


def train_only(model: YOLOPose, prefixes: tuple[str, ...]) -> None:
    """Leave only the parameters whose names start with one of ``prefixes`` trainable (in place;
    :func:`hold_frozen_modules` then keeps the frozen parts in eval mode while training).

    Raises ``ValueError`` for a prefix that names no trainable parameter (a typo would otherwise
    train nothing), listing the model's top-level parts.
    """
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    for prefix in prefixes:
        if not any(n.startswith(prefix) for n, _ in named):
            parts = sorted({".".join(n.split(".")[:2]) for n, _ in named})
            raise ValueError(f"--train-only {prefix!r} names no trainable parameter of this model; "
                             f"its parts: {', '.join(parts)}")
    for n, p in named:
        p.requires_grad_(n.startswith(tuple(prefixes)))


def hold_frozen_modules(model: torch.nn.Module) -> None:
    """Every submodule whose parameters are all frozen runs in eval mode (in place): under
    ``train_only`` the rest keep their BatchNorm statistics too, and the trained parts see the
    network as it runs at inference (no dropout in the frozen parts)."""
    for module in model.modules():
        params = list(module.parameters())
        if params and not any(p.requires_grad for p in params):
            module.eval()


def match_state_layout(optimizer: torch.optim.Optimizer) -> None:
    """Give every optimiser state tensor its parameter's memory layout (strides), in place.

    A run resumed with channels-last weights from states stored in another layout would
    otherwise be stepped wrongly by the fused AdamW kernel, which pairs elements by memory
    position (measured: a 0.16 weight error after one step).
    """
    for group in optimizer.param_groups:
        for p in group["params"]:
            state = optimizer.state.get(p, {})
            for key, value in state.items():
                if torch.is_tensor(value) and value.shape == p.shape and value.stride() != p.stride():
                    state[key] = torch.empty_like(p, dtype=value.dtype).copy_(value)


def _float_outputs(outputs: dict) -> dict:
    """Network outputs (maybe bf16 under autocast) -> float32, aux layers and proposals included."""
    out = {k: v.float() for k, v in outputs.items() if k not in ("aux_outputs", "enc_outputs")}
    if "aux_outputs" in outputs:
        out["aux_outputs"] = [{k: v.float() for k, v in aux.items()} for aux in outputs["aux_outputs"]]
    if "enc_outputs" in outputs:
        out["enc_outputs"] = {k: v.float() for k, v in outputs["enc_outputs"].items()}
    return out


def init_worker(_worker_id: int, nice: int = 0) -> None:
    """DataLoader worker start: one OpenCV thread (torch gives workers one thread), then ``os.nice(nice)``.

    OpenCV's pool defaults to one thread per core, which would spread a worker's resizes and colour
    conversions over the cores the training step is using. Training on the CPU passes
    ``WORKER_NICE_CPU``: the worker then runs when the step leaves a core idle (its single-threaded
    phases) instead of preempting one of the step's threads, which stalls the other at the next
    barrier; ~9 % more images/s on 2 cores with data wait 1-4 % (docs/training.md).
    """
    cv2.setNumThreads(1)
    if nice:
        os.nice(nice)


class _PhaseClock:
    """Wall seconds of the phases of one step (``Trainer.phase_s``; CUDA is synchronised at each lap)."""

    def __init__(self, device: torch.device) -> None:
        self.cuda = device.type == "cuda"
        self.laps: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        if self.cuda:
            torch.cuda.synchronize()
        now = time.perf_counter()
        self.laps[name], self._last = now - self._last, now


def _rank_seed(seed: int, rank: int) -> int:
    return int.from_bytes(hashlib.sha256(f"yolopose-train:{seed}:{rank}".encode()).digest()[:8], "little")


class Trainer:
    """One process of a training run; :meth:`run` trains from the start or the last checkpoint."""

    def __init__(self, options: TrainOptions, world: World) -> None:
        self._started = time.monotonic()  # this process's part of the run's training seconds starts here
        self._seconds_before = 0.0  # the resumed checkpoint's training seconds
        options.validate()
        self.options, self.world = options, world
        self.out = Path(options.out)
        self.dataset: PoseDataset = open_datasets(options.data, options.config, augment=options.augment)
        torch.manual_seed(options.seed)  # identical initial weights on every rank
        self.model = YOLOPose(options.config, self.dataset.class_names).to(world.device)
        if options.init_from is not None:
            self._init_from(options.init_from)
        if options.backbone_weights is not None:  # after init_from: the explicit file wins for the backbone
            load_backbone_weights(self.model.backbone, options.backbone_weights)
        if options.rotest_weights is not None:  # and for RotEst
            load_rotest_weights(self.model.rotest, options.rotest_weights)
        objects = self.dataset.objects
        self.criterion = SetCriterion.from_config(options.config, objects.stacked_points(options.config.num_classes),
                                                  objects.symmetric_mask(options.config.num_classes)).to(world.device)
        self.precision = resolve_precision(options.precision, world.device)
        if self.precision == "bf16" and world.device.type == "cpu":  # oneDNN's bf16 layout for weights too:
            self.model.backbone.to(memory_format=torch.channels_last)  # ~12 % less backbone time per step (measured)
        self.inputs: Dataset = self.dataset
        if options.cache_features:
            levels, _ = load_or_compute(self.dataset, self.model, self.precision, options.feature_cache_dir,
                                        progress=world.is_main and options.progress, workers=options.workers)
            self.inputs = CachedFeatureDataset(self.dataset, levels)
        if options.train_only:
            train_only(self.model, options.train_only)
        self._trainable = [p for p in self.model.parameters() if p.requires_grad]
        self.ema = build_ema(self.model, options.ema_decay) if options.ema_decay else None
        self.optimizer = torch.optim.AdamW(param_groups(self.model, options), lr=options.lr,
                                           weight_decay=options.weight_decay, eps=options.adam_eps, fused=True)
        self.start_iteration = 0
        torch.manual_seed(_rank_seed(options.seed, world.rank))  # dropout streams differ per rank
        if world.device.type == "cuda":
            torch.cuda.manual_seed(_rank_seed(options.seed, world.rank))
        if options.resume:
            self._resume()
        elif latest_checkpoint(self.out) is not None:
            raise FileExistsError(f"{self.out} already holds checkpoints; pass --resume to continue that run "
                                  "or choose a new --out")
        self.ddp = (DistributedDataParallel(self.model, device_ids=[world.local_rank] if world.device.type == "cuda" else None)
                    if world.distributed else self.model)

    def _resume(self) -> None:
        folder = latest_checkpoint(self.out)
        if folder is None:
            raise FileNotFoundError(f"--resume: {self.out} has no checkpoint yet; start the run without --resume")
        state = load_train_state(folder)
        expected = self._run_key()
        stored = dict(state.run)
        if isinstance(stored.get("config"), dict):  # config fields added since the run began take their defaults
            stored["config"] = YOLOPoseConfig.from_dict(stored["config"]).to_dict()
        for run in (stored, expected):  # settings at their defaults are not recorded (resume_key)
            run.setdefault("adam_eps", ADAM_EPS)
            run.setdefault("lr_warmup_iters", 0)
            run.setdefault("train_only", [])
        changed = setting_changes(stored, expected)
        if changed:
            raise ValueError(resume_refusal(folder, self.out, changed))
        if state.ema is not None and self.ema is None:
            raise ValueError(f"--resume from {folder}: the run keeps a weight average (--ema {state.run['ema_decay']}); "
                             "resume with the same --ema")
        resumed = load_model_checkpoint(folder)
        self._seconds_before = float(resumed.metadata.get(TRAIN_SECONDS_KEY, 0.0))
        saved = resumed.model.state_dict()
        if self.ema is not None:  # the checkpoint's model is the average; the trained weights are in the state
            self.ema.module.load_state_dict(saved)
            self.ema.n_averaged.fill_(int(state.ema["updates"]))
            saved = state.ema["training_weights"]
        self.model.load_state_dict(saved)
        self.optimizer.load_state_dict(state.optimizer)
        match_state_layout(self.optimizer)
        # clone(): set_rng_state reads a row view's storage from its start, not from the row
        torch.set_rng_state(state.rng_cpu[self.world.rank].clone())
        if state.rng_cuda is not None and self.world.device.type == "cuda":
            torch.cuda.set_rng_state(state.rng_cuda[self.world.rank].clone())
        self.start_iteration = state.iteration

    def _init_from(self, path: Path) -> None:
        """Start from the weights of checkpoint ``path`` (its network config must equal this run's; the losses and
        :data:`TRAINING_CHOICES` may differ).

        The options of :data:`INIT_FROM_OPTIONS` may differ: parameters the checkpoint lacks
        (``keypoint_box_features``, ``query_selection``'s heads, ``translation_box_input``'s
        embedding, whose zero last layer leaves the checkpoint's translations as they were) keep
        this run's initialisation, and
        a layer whose output means something else keeps it too: the keypoint head's last layer
        under another ``keypoint_anchor`` (zeros for ``"box"``: every keypoint at the box centre),
        the box head's last layer when ``query_selection`` changes (it then refines a proposal), the
        translation head's last layer under another ``translation_anchor``.
        """
        ckpt = load_model_checkpoint(path)
        theirs, ours = ckpt.config.to_dict(), self.options.config.to_dict()
        theirs["loss"], ours["loss"] = theirs["loss"]["class_loss"], ours["loss"]["class_loss"]  # it sizes the class head
        changed = {k for k in INIT_FROM_OPTIONS if theirs.pop(k) != ours.pop(k)}
        for k in TRAINING_CHOICES:
            theirs.pop(k, None), ours.pop(k, None)
        if theirs != ours:
            diff = "; ".join(f"{k}: {a!r} there, {b!r} here" for k, a, b in setting_changes(theirs, ours))
            raise ValueError(f"--init-from {path}: its network config differs from this run's ({diff})")
        heads = self.model.heads
        fresh = (([f"heads.keypoint_head.layers.{len(heads.keypoint_head.layers) - 1}."] if "keypoint_anchor" in changed else [])
                 + ([f"heads.bbox_head.layers.{len(heads.bbox_head.layers) - 1}."] if "query_selection" in changed else [])
                 + ([f"heads.translation_head.layers.{len(heads.translation_head.layers) - 1}."]
                    if "translation_anchor" in changed else []))
        weights = self.model.state_dict()
        weights.update({k: v.float() for k, v in ckpt.model.state_dict().items()
                        if k in weights and not k.startswith(tuple(fresh))})
        self.model.load_state_dict(weights)
        if changed:
            print(f"--init-from {path}: options {sorted(changed)} differ from the checkpoint's; their parameters start fresh")

    def _run_key(self) -> dict:
        """Settings a resumed run must share with this one: options, world size, dataset size."""
        return self.options.resume_key() | {"world_size": self.world.size, "images": len(self.dataset)}

    def loader(self) -> DataLoader:
        o = self.options
        sampler = DrawSampler(len(self.dataset), o.batch, o.seed, self.start_iteration, self.world.rank, self.world.size)
        # cached maps live in memory: workers would only copy them between processes
        workers = 0 if o.cache_features else o.workers
        return DataLoader(self.inputs, batch_size=o.batch, sampler=sampler, num_workers=workers,
                          multiprocessing_context=worker_context(workers),
                          collate_fn=collate_features if o.cache_features else collate,
                          pin_memory=self.world.device.type == "cuda", generator=torch.Generator().manual_seed(o.seed),
                          worker_init_fn=partial(init_worker, nice=WORKER_NICE_CPU if self.world.device.type == "cpu" else 0))

    def train_seconds(self) -> float:
        """Wall seconds this run has trained: the resumed checkpoint's, plus this process's since it began
        (setup and feature loading included); a checkpoint records it as ``train_seconds``, so the time an
        interrupted process spent up to its last checkpoint stays counted, and only the time after it is lost."""
        return self._seconds_before + time.monotonic() - self._started

    def _save(self, iteration: int) -> Path | None:
        """Checkpoint after ``iteration`` completed iterations (all ranks take part, rank 0 writes)."""
        cuda = self.world.device.type == "cuda"
        rng_cpu = all_gather_tensor(self.world, torch.get_rng_state())
        rng_cuda = all_gather_tensor(self.world, torch.cuda.get_rng_state().to(self.world.device)).cpu() if cuda else None
        path = None
        if self.world.is_main:
            ema = None if self.ema is None else {"training_weights": self.model.state_dict(),
                                                 "updates": int(self.ema.n_averaged)}
            state = TrainState(iteration, self.optimizer.state_dict(), rng_cpu, rng_cuda,
                               self._run_key(), ema)
            model = self.model if self.ema is None else self.ema.module  # the average is the checkpoint's model
            path = save_train_checkpoint(self.out, model, self.options.config, self.dataset.class_names,
                                         self.dataset.objects.models_hash, state,
                                         {"iteration": iteration, TRAIN_SECONDS_KEY: round(self.train_seconds(), 2)},
                                         self.options.keep_checkpoints)
            if (self.out / "log.jsonl").is_file():
                plot_losses({self.out.name: self.out}, self.out / "loss.png")
        barrier(self.world)
        return path

    def _write_run_file(self) -> None:
        o = self.options
        info = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(o).items() if k != "config"}
        info.update(config=o.config.to_dict(), data=[str(d) for d in o.data], world_size=self.world.size,
                    images=len(self.dataset), class_names=list(self.dataset.class_names))
        (self.out / "run.json").write_text(json.dumps(info, indent=2))

    def step(self, iteration: int, images: torch.Tensor, targets: list[dict]) -> dict[str, torch.Tensor]:
        """One optimiser step at 0-based ``iteration``; returns the detached loss terms."""
        o, dev = self.options, self.world.device
        for group in self.optimizer.param_groups:
            group["lr"] = group["base_lr"] * lr_factor(o, iteration)
        if isinstance(images, list):  # cached backbone maps
            images = [m.to(dev, non_blocking=True) for m in images]
        else:  # uint8 (B, h, w, 3) from the workers, normalised here; channels-last is oneDNN's fast CPU layout
            images = normalise(images.to(dev, non_blocking=True),
                               torch.channels_last if dev.type == "cpu" else torch.contiguous_format)
        targets = [{k: v.to(dev, non_blocking=True) for k, v in t.items()} for t in targets]
        clock = _PhaseClock(dev)
        with autocast(self.precision, dev):
            outputs = self.ddp(images)
        clock.lap("forward")
        losses = self.criterion(_float_outputs(outputs), targets, pose_loss_scale(o.config.loss, iteration))
        clock.lap("criterion")
        if not torch.isfinite(losses["loss"]):
            bad = {k: float(v) for k, v in losses.items() if not torch.isfinite(v)}
            raise FloatingPointError(f"non-finite loss at iteration {iteration}: {bad}; lower --lr or check the data")
        self.optimizer.zero_grad(set_to_none=True)
        losses["loss"].backward()
        clock.lap("backward")
        torch.nn.utils.clip_grad_norm_(self._trainable, o.clip_max_norm, foreach=True)  # one fused norm
        self.optimizer.step()
        if self.ema is not None:
            self.ema.update_parameters(self.model)
        clock.lap("optimizer")
        self.phase_s = clock.laps
        return {k: v.detach() for k, v in losses.items() if k in LOGGED_TERMS}

    def run(self) -> Path | None:
        """Train to ``stop_at`` (or ``iters``), or to the first iteration that ends past ``deadline``;
        returns the last checkpoint folder (on rank 0)."""
        o, main = self.options, self.world.is_main
        end = o.stop_at or o.iters
        last = latest_checkpoint(self.out) if o.resume else None
        if self.start_iteration >= end:
            return last
        if main:
            self.out.mkdir(parents=True, exist_ok=True)
            self._write_run_file()
            self._truncate_log()
        writer = SummaryWriter(str(self.out / "tensorboard"), purge_step=self.start_iteration) if main else None
        log = (self.out / "log.jsonl").open("a") if main else None
        bar = tqdm(total=end, initial=self.start_iteration, desc="train", unit="it", dynamic_ncols=True,
                   disable=not (main and o.progress))
        self.model.train()
        if o.train_only:
            hold_frozen_modules(self.model)
        batches = iter(self.loader())
        started, seen = time.perf_counter(), 0
        try:
            for iteration in range(self.start_iteration, end):
                images, targets, _ = next(batches)
                losses = self.step(iteration, images, targets)
                seen += len(targets) * self.world.size
                done = iteration + 1
                past_deadline = self._past_deadline()
                if done % o.log_every == 0 or done == end or past_deadline:
                    terms = dict(zip(losses, all_reduce_mean(self.world, torch.stack(list(losses.values()))).tolist()))
                    if main:
                        rate = seen / (time.perf_counter() - started)
                        self._log(writer, log, done, terms, rate)
                        bar.set_postfix(loss=f"{terms['loss']:.3f}", img_s=f"{rate:.1f}")
                bar.update(1)
                if done % o.ckpt_every == 0 or done == end or past_deadline:
                    last = self._save(done)
                if past_deadline:
                    break
        finally:
            bar.close()
            if main:
                writer.close()
                log.close()
        return last

    def _past_deadline(self) -> bool:
        """Whether ``deadline`` has passed on any rank (all ranks stop together)."""
        if self.options.deadline is None:
            return False
        late = torch.tensor([float(time.time() >= self.options.deadline)])
        return bool(all_reduce_mean(self.world, late).item() > 0)

    def _truncate_log(self) -> None:
        """Drop ``log.jsonl`` entries past the checkpoint being resumed (left by a crashed session)."""
        path = self.out / "log.jsonl"
        if path.is_file():
            keep = [line for line in path.read_text().splitlines()
                    if line.strip() and json.loads(line)["iteration"] <= self.start_iteration]
            path.write_text("".join(line + "\n" for line in keep))

    def _log(self, writer: SummaryWriter, log, iteration: int, terms: dict[str, float], images_per_s: float) -> None:
        lrs = {f"lr/group{i}": g["lr"] for i, g in enumerate(self.optimizer.param_groups)}
        for k, v in terms.items():
            writer.add_scalar(f"train/{k}", v, iteration)
        for k, v in lrs.items():
            writer.add_scalar(k, v, iteration)
        writer.add_scalar("train/images_per_s", images_per_s, iteration)
        log.write(json.dumps({"iteration": iteration, **terms, **lrs, "images_per_s": images_per_s}) + "\n")
        log.flush()


def train(options: TrainOptions) -> Path | None:
    """Run training in this process (one rank of a ``torchrun`` world, or alone).

    Returns the newest checkpoint folder on rank 0 (None on other ranks).
    """
    world = init_world(options.device)
    try:
        return Trainer(options, world).run()
    finally:
        shutdown(world)
