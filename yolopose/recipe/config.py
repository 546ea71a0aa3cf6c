"""Declared training recipes: the data to render, the model, and the phases of the schedule.

A recipe is a JSON file (the built-in ones in ``yolopose/recipe/configs/``; ``yolopose recipe
--config NAME_OR_FILE``). Its phases are fractions of one iteration budget that
:mod:`yolopose.recipe.plan` sizes from ``--minutes``; each phase starts from the previous one's
weights with its own loss settings and learning rate. Keys::

    {"name": str, "model": {"preset": str, "set": {KEY: VALUE}}, "backbone": "efficientnet_lite0",
     "batch": int, "seed": int,
     "data": {"train": {"images_per_minute": float, "min_images": int, "max_images": int,
                        "images_per_scene": int, "mix": {TRAIN_SPLIT: share}},
              "objects": [str] | null,
              "held_out": {"dev": int, "val": int, "test": int, "test_randomized": int,
                           "dev_clutter" | "dev_shift" | "dev_wrist" | "test_clutter" | "test_shift" |
                           "test_wrist": int (optional)},
              "shards": int, "format": "jpg" | "png"},
     "probe_iters": int, "curve_points": int, "dev_eval_images": int, "reserve_minutes": float,
     "max_iters": int | null, "rotest_steps": int (optional, default 0),
     "interpolate": {"weights": [float], "splits": [DEV_SPLIT], "images": int, "max_drop": float,
                     "soups": [[float]] (optional)} (optional),
     "phases": [{"name": str, "fraction": float, "lr": float, "lr_drop": float, "adam_eps": float,
                 "warmup": float, "ema": float, "train_only": [PREFIX], "set": {KEY: VALUE}}]}

``set`` entries are :func:`yolopose.config.load_config` overrides (dotted keys for the loss); a
phase's ``set`` applies on top of the model's. ``lr_drop`` is the fraction of the phase after which
its learning rate drops 10x (1 = never); ``warmup`` the fraction over which it ramps up linearly
first (0 = none: each phase starts a fresh AdamW, whose first steps move every weight by about
the learning rate); ``ema`` > 0 keeps a moving average of the phase's weights with that decay
(:mod:`yolopose.engine.ema`), which its checkpoints, and so the next phase, take; ``train_only``
lists the parameter-name prefixes that alone train in the phase (e.g. ``["heads.translation"]``:
a phase that fits the translation head on the trained network; absent = everything trains).
``rotest_steps`` > 0 trains RotEst alone on the training splits' annotations for that many steps
(:mod:`yolopose.engine.rotest_pretrain`, on the clock) and starts phase 1's RotEst from it.
``interpolate`` (a fine-tune's, with ``--init-from``): after training, the release is the blend
``(1 - w) * base + w * trained`` (base: the init, or ``--blend-with``) whose ``w`` (of ``weights``, and 0)
scores best on the first ``images`` images of the ``splits``, among those that lose at most ``max_drop``
AUC points against the base on any of them (:mod:`yolopose.recipe.interpolate`). ``soups`` adds candidates
that also weigh earlier fine-tunes of a chain: each a weight vector over (base, *``--soup-with``, trained)
summing to 1, scored only when ``--soup-with`` names those checkpoints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from yolopose.config import YOLOPoseConfig, load_config
from yolopose.engine.options import ADAM_EPS, check_ema_decay
from yolopose.recipe.protocol import HELD_OUT, SCENARIO_DEV, SCENARIO_HELD_OUT, TRAIN

BUILT_IN = ("cpu", "finetune", "toy")


#: Phase keys left out of a recorded recipe while off, so folders recorded before them still resume.
OPTIONAL_PHASE_KEYS = ("warmup", "ema", "train_only")


@dataclass(frozen=True)
class PhaseSpec:
    """One phase: a share of the planned iterations with its own loss settings and learning rate."""

    name: str
    fraction: float
    lr: float = 2e-4
    lr_drop: float = 1.0
    adam_eps: float = ADAM_EPS
    warmup: float = 0.0  # the fraction of the phase over which its learning rate ramps up (TrainOptions.lr_warmup_iters)
    ema: float = 0.0  # decay of the phase's weight average (TrainOptions.ema_decay; 0 = none)
    train_only: tuple[str, ...] = ()  # parameter-name prefixes that alone train (TrainOptions.train_only; () = all)
    set: dict = field(default_factory=dict)

    def warmup_iters(self, iters: int) -> int:
        """Warm-up iterations of this phase when it trains ``iters`` iterations."""
        return min(iters, round(self.warmup * iters))


@dataclass(frozen=True)
class TrainDataSpec:
    """How many training images to render: ``images_per_minute`` x budget, clamped to [min, max]."""

    images_per_minute: float
    min_images: int
    max_images: int
    images_per_scene: int = 4
    mix: dict[str, float] = field(default_factory=lambda: {"train_synt": 1.0})

    def images_for(self, minutes: float) -> int:
        """All training images of a ``minutes`` budget."""
        return int(min(self.max_images, max(self.min_images, round(self.images_per_minute * minutes))))

    def split_images(self, minutes: float) -> dict[str, int]:
        """Images of each training split (``mix`` shares of :meth:`images_for`, each >= 1)."""
        total = self.images_for(minutes)
        return {name: max(1, round(share * total)) for name, share in self.mix.items()}


@dataclass(frozen=True)
class InterpolationSpec:
    """The weight interpolation of a fine-tune (module docstring): the trained share ``w`` of each candidate,
    the dev splits and images that score them, and the most AUC points a chosen blend may lose on one."""

    weights: tuple[float, ...]
    splits: tuple[str, ...] = ("dev",)
    images: int = 100
    max_drop: float = 0.3
    soups: tuple[tuple[float, ...], ...] = ()  # weight vectors over (base, *--soup-with, trained), each summing to 1

    def evaluations(self) -> int:
        """Evaluations the choice takes: every candidate and the base on every split."""
        return (len(self.weights) + len(self.soups) + 1) * len(self.splits)

    def to_dict(self) -> dict:
        return {"weights": list(self.weights), "splits": list(self.splits), "images": self.images,
                "max_drop": self.max_drop, **({"soups": [list(v) for v in self.soups]} if self.soups else {})}


@dataclass(frozen=True)
class RecipeConfig:
    """A parsed recipe (module docstring)."""

    name: str
    preset: str
    model_set: dict
    train_data: TrainDataSpec
    held_out: dict[str, int]
    phases: tuple[PhaseSpec, ...]
    backbone: str = "efficientnet_lite0"
    batch: int = 32
    seed: int = 0
    shards: int = 2
    image_format: str = "jpg"
    objects: tuple[str, ...] | None = None  # render-dataset --objects of every split; None = all 21
    probe_iters: int = 10
    curve_points: int = 8
    dev_eval_images: int = 100
    reserve_minutes: float = 3.0
    max_iters: int | None = None
    rotest_steps: int = 0  # steps of `yolopose pretrain-rotest` on the training splits before phase 1 (0 = none)
    interpolate: InterpolationSpec | None = None  # a fine-tune's blend with its start or --blend-with (None = none)

    def model_config(self, phase: PhaseSpec | None = None) -> YOLOPoseConfig:
        """The network and loss config of ``phase`` (the model's own without one)."""
        settings = {**self.model_set, **(phase.set if phase else {})}
        return load_config(self.preset, [f"{k}={json.dumps(v)}" for k, v in settings.items()])

    def interpolation_s(self, eval_s: float) -> float:
        """Seconds the weight interpolation's evaluations take at ``eval_s`` per dev evaluation of
        ``dev_eval_images`` images (0 without one)."""
        if self.interpolate is None:
            return 0.0
        return self.interpolate.evaluations() * eval_s * self.interpolate.images / self.dev_eval_images

    def to_dict(self) -> dict:
        return {"name": self.name, "model": {"preset": self.preset, "set": self.model_set}, "backbone": self.backbone,
                "batch": self.batch, "seed": self.seed,
                "data": {"train": {**self.train_data.__dict__, "mix": dict(self.train_data.mix)},
                         "held_out": self.held_out, "shards": self.shards, "format": self.image_format,
                         "objects": list(self.objects) if self.objects else None},
                "probe_iters": self.probe_iters, "curve_points": self.curve_points,
                "dev_eval_images": self.dev_eval_images, "reserve_minutes": self.reserve_minutes,
                "max_iters": self.max_iters, **({"rotest_steps": self.rotest_steps} if self.rotest_steps else {}),
                **({"interpolate": self.interpolate.to_dict()} if self.interpolate else {}),
                "phases": [{k: list(v) if isinstance(v, tuple) else v for k, v in p.__dict__.items()
                            if k not in OPTIONAL_PHASE_KEYS or v} for p in self.phases]}


def _phase(entry: dict, where: str) -> PhaseSpec:
    unknown = set(entry) - set(PhaseSpec.__dataclass_fields__)
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; a phase has {sorted(PhaseSpec.__dataclass_fields__)}")
    only = entry.get("train_only", ())
    if not isinstance(only, (list, tuple)) or not all(isinstance(p, str) and p for p in only):
        raise ValueError(f"{where}: train_only must be a list of parameter-name prefixes, got {only!r}")
    phase = PhaseSpec(**{**entry, "train_only": tuple(only)})
    if not 0.0 < phase.fraction <= 1.0:
        raise ValueError(f"{where}: fraction must be in (0, 1], got {phase.fraction}")
    if not 0.0 < phase.lr_drop <= 1.0:
        raise ValueError(f"{where}: lr_drop must be in (0, 1], got {phase.lr_drop}")
    if not 0.0 <= phase.warmup < phase.lr_drop:
        raise ValueError(f"{where}: warmup must be in [0, lr_drop), got {phase.warmup}")
    check_ema_decay(phase.ema, f"{where}: ema")
    if not phase.lr > 0 or not phase.adam_eps > 0:
        raise ValueError(f"{where}: lr and adam_eps must be > 0")
    return phase


def _interpolation(entry: dict, where: str) -> InterpolationSpec:
    unknown = set(entry) - set(InterpolationSpec.__dataclass_fields__)
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; it has {sorted(InterpolationSpec.__dataclass_fields__)}")

    def number(w: object) -> bool:
        return isinstance(w, (int, float)) and not isinstance(w, bool)

    soups = entry.get("soups", ())
    if not isinstance(soups, (list, tuple)) or not all(isinstance(v, (list, tuple)) for v in soups):
        raise ValueError(f"{where}: soups must be a list of weight lists, got {soups!r}")
    spec = InterpolationSpec(**{**entry, "weights": tuple(entry.get("weights", ())),
                                "splits": tuple(entry.get("splits", ("dev",))),
                                "soups": tuple(tuple(v) for v in soups)})
    if not all(number(w) and 0.0 < w <= 1.0 for w in spec.weights) or not (spec.weights or spec.soups):
        raise ValueError(f"{where}: weights must be trained shares in (0, 1] (0, the base, is always a candidate), "
                         f"got {list(spec.weights)}")
    for v in spec.soups:
        if len(v) < 3 or not all(number(w) and w >= 0 for w in v) or abs(sum(v) - 1.0) > 1e-6:
            raise ValueError(f"{where}: each soup weighs the base, the --soup-with checkpoints and the trained weights "
                             f"(at least 3 weights, each >= 0, summing to 1), got {list(v)}")
    if len({len(v) for v in spec.soups}) > 1 or len(set(spec.soups)) != len(spec.soups):
        raise ValueError(f"{where}: soups must all have one length (the same members) and not repeat, got "
                         f"{[list(v) for v in spec.soups]}")
    if len(set(spec.weights)) != len(spec.weights):
        raise ValueError(f"{where}: weights repeat: {list(spec.weights)}")
    dev = ("dev", *SCENARIO_DEV)
    if not spec.splits or any(s not in dev for s in spec.splits):
        raise ValueError(f"{where}: splits must be development splits ({', '.join(dev)}): the choice is made on "
                         f"dev, never on val or test; got {list(spec.splits)}")
    if spec.images < 1 or not spec.max_drop >= 0:
        raise ValueError(f"{where}: images must be >= 1 and max_drop >= 0, got {spec.images}, {spec.max_drop}")
    return spec


def parse_recipe(data: dict, source: str = "recipe") -> RecipeConfig:
    """A :class:`RecipeConfig` from the JSON layout of the module docstring, with every value checked."""
    try:
        model, data_section = data["model"], data["data"]
        phases = tuple(_phase(p, f"{source}: phase {i} ({p.get('name', '?')})") for i, p in enumerate(data["phases"]))
        train = data_section["train"]
        train_data = TrainDataSpec(**train)
        known = {"name", "model", "data", "phases", "backbone", "batch", "seed", "probe_iters", "curve_points",
                 "dev_eval_images", "reserve_minutes", "max_iters", "rotest_steps", "interpolate"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"{source}: unknown keys {sorted(unknown)}; known: {sorted(known)}")
        recipe = RecipeConfig(
            name=data["name"], preset=model["preset"], model_set=dict(model.get("set", {})), train_data=train_data,
            held_out={k: int(v) for k, v in data_section["held_out"].items()}, phases=phases,
            **{k: data[k] for k in ("backbone", "batch", "seed", "probe_iters", "curve_points", "dev_eval_images",
                                    "reserve_minutes", "max_iters", "rotest_steps") if k in data},
            shards=int(data_section.get("shards", 2)), image_format=data_section.get("format", "jpg"),
            objects=tuple(data_section["objects"]) if data_section.get("objects") else None,
            interpolate=_interpolation(data["interpolate"], f"{source}: interpolate") if "interpolate" in data else None)
    except KeyError as err:
        raise ValueError(f"{source}: missing key {err}; see yolopose.recipe.config for the layout") from err
    except TypeError as err:
        raise ValueError(f"{source}: {err}") from err
    _check(recipe, source)
    return recipe


def _check(recipe: RecipeConfig, source: str) -> None:
    if not recipe.phases:
        raise ValueError(f"{source}: no phases")
    names = [p.name for p in recipe.phases]
    if len(set(names)) != len(names):
        raise ValueError(f"{source}: phase names must be distinct, got {names}")
    total = sum(p.fraction for p in recipe.phases)
    if abs(total - 1.0) > 1e-6:
        raise ValueError(f"{source}: phase fractions must sum to 1, they sum to {total:.6f}")
    missing = [s for s in ("dev", "val", *HELD_OUT) if recipe.held_out.get(s, 0) < 1]
    if missing:
        raise ValueError(f"{source}: data.held_out needs >= 1 image for each of {missing}")
    unknown = sorted(set(recipe.held_out) - {"dev", *SCENARIO_DEV, "val", *HELD_OUT, *SCENARIO_HELD_OUT})
    if unknown:
        raise ValueError(f"{source}: data.held_out names unknown splits {unknown}; held-out splits are "
                         f"{', '.join(('dev',) + SCENARIO_DEV + ('val',) + HELD_OUT + SCENARIO_HELD_OUT)}")
    for name in ("batch", "probe_iters", "curve_points", "dev_eval_images", "shards"):
        if getattr(recipe, name) < 1:
            raise ValueError(f"{source}: {name} must be >= 1, got {getattr(recipe, name)}")
    if recipe.rotest_steps < 0:
        raise ValueError(f"{source}: rotest_steps must be >= 0 (0 = no RotEst pretraining), got {recipe.rotest_steps}")
    if recipe.interpolate:
        missing = [s for s in recipe.interpolate.splits if recipe.held_out.get(s, 0) < 1]
        if missing:
            raise ValueError(f"{source}: interpolate scores on {missing}: list them in data.held_out with their images")
    if recipe.image_format not in ("jpg", "png"):
        raise ValueError(f"{source}: data.format must be jpg or png, got {recipe.image_format!r}")
    t = recipe.train_data
    unknown = sorted(set(t.mix) - set(TRAIN))
    if unknown or not t.mix:
        raise ValueError(f"{source}: data.train.mix names training splits of the protocol ({', '.join(TRAIN)}); "
                         f"got {sorted(t.mix)}")
    if abs(sum(t.mix.values()) - 1.0) > 1e-6 or min(t.mix.values()) <= 0:
        raise ValueError(f"{source}: data.train.mix shares must be > 0 and sum to 1, got {t.mix}")
    if not 1 <= t.min_images <= t.max_images:
        raise ValueError(f"{source}: data.train needs 1 <= min_images <= max_images, got {t.min_images}, {t.max_images}")
    config = recipe.model_config()
    if not config.freeze_backbone:
        raise ValueError(f"{source}: the recipe caches backbone features, so the model needs freeze_backbone=true")
    for phase in recipe.phases:
        recipe.model_config(phase)  # every override names a real field


def load_recipe(name_or_path: str | Path) -> RecipeConfig:
    """A built-in recipe by name (:data:`BUILT_IN`) or a recipe JSON file."""
    if str(name_or_path) in BUILT_IN:
        text = resources.files("yolopose.recipe").joinpath("configs", f"{name_or_path}.json").read_text()
        return parse_recipe(json.loads(text), f"recipe {name_or_path}")
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(f"--config {name_or_path}: neither a built-in recipe ({', '.join(BUILT_IN)}) nor a JSON file")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"--config {path}: not valid JSON ({err})") from err
    return parse_recipe(data, str(path))
