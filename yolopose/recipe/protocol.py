"""The data protocol: which rendered split is for what, and the seeds that make them disjoint.

Every image split the project renders for training or scoring the estimator is listed here, once.
``ycb-grasp render-dataset --seed S`` draws scene ``s`` from ``SeedSequence(S, (s,))`` and its
view ``k`` from ``SeedSequence(S, (s, k))``, so splits of different base seeds share no scene; the
closed-loop evaluations reset the env with small integer seeds (``ycb-grasp evaluate
--seed``, 20000 + i for the reported tables), never with these 64-bit hashes.

Use of each split (docs/training.md#the-data-protocol):

* ``train_synt``, ``train_clutter``, ``train_shift``, ``train_wrist``: what the network learns from
  (the pick scenario's scenes, the clutter scenario's piles, the shift scenario's views and
  corruptions, the wrist camera's views at pre-grasp poses).
* ``dev``: learning curves, probes, ablations, every choice made while developing; ``dev_clutter``,
  ``dev_shift``, ``dev_wrist``: the same for the harder scenarios' views (e.g. a fine-tune's weight
  interpolation, :mod:`yolopose.recipe.interpolate`).
* ``val``: calibration only (the detection score threshold, by the recipe itself; the fixed camera's
  translation sigmas for the second look's fusion, ``ycb-grasp calibrate-fusion``); ``val_wrist``:
  the wrist camera's sigmas.
* ``test``, ``test_randomized`` (and ``test_clutter``, ``test_shift``, ``test_wrist``, the harder views'):
  scored once per shipped checkpoint, never looked at to choose anything.
"""

from __future__ import annotations

from dataclasses import dataclass

RANDOMIZED = "lighting,table,camera"  # the env's domain randomisation, as render-dataset's --randomize
#: the training splits' randomisation: also the clear task's place-zone mark in half of the scenes, a
#: background that YCBClear-v0 shows and the held-out pick splits do not
TRAIN_RANDOMIZED = RANDOMIZED + ",place_zone"


@dataclass(frozen=True)
class SplitSpec:
    """One rendered split: its BOP folder name, base seed, randomisation and what it is used for."""

    name: str
    seed: int
    randomize: str
    purpose: str
    scenario: str = "pick"  # render-dataset --scenario (ycb_grasp.tasks.scenarios)
    camera: str = "scene"  # render-dataset --camera: the fixed camera, or the wrist camera at pre-grasp poses


SPLITS: dict[str, SplitSpec] = {s.name: s for s in (
    SplitSpec("train_synt", 0, TRAIN_RANDOMIZED, "training images"),
    SplitSpec("train_clutter", 100, TRAIN_RANDOMIZED, "training images of the clutter scenario's piles", "clutter"),
    SplitSpec("train_shift", 101, TRAIN_RANDOMIZED, "training images of the shift scenario's views and corruptions", "shift"),
    SplitSpec("train_wrist", 102, TRAIN_RANDOMIZED, "training images of the wrist camera at pre-grasp poses", camera="wrist"),
    SplitSpec("dev", 3000, RANDOMIZED, "learning curves, probes, ablations"),
    SplitSpec("dev_clutter", 3100, RANDOMIZED, "choices made on the clutter scenario's piles", "clutter"),
    SplitSpec("dev_shift", 3101, RANDOMIZED, "choices made on the shift scenario's views and corruptions", "shift"),
    SplitSpec("dev_wrist", 3102, RANDOMIZED, "choices made on wrist-camera views", camera="wrist"),
    SplitSpec("val", 4000, RANDOMIZED, "calibrating the detection score threshold"),
    SplitSpec("val_wrist", 4102, RANDOMIZED, "calibrating the second look's fusion on wrist-camera views",
              camera="wrist"),
    SplitSpec("test", 1000, "", "held-out score of a shipped checkpoint (nominal camera)"),
    SplitSpec("test_randomized", 2000, RANDOMIZED, "held-out score of a shipped checkpoint (randomised look)"),
    SplitSpec("test_clutter", 1100, RANDOMIZED, "held-out score on the clutter scenario's piles", "clutter"),
    SplitSpec("test_shift", 1101, RANDOMIZED, "held-out score on the shift scenario's views and corruptions", "shift"),
    SplitSpec("test_wrist", 1102, RANDOMIZED, "held-out score on wrist-camera views", camera="wrist"),
)}
#: Training splits (what a recipe's ``data.train.mix`` may name); other scenarios' splits take
#: base seeds 100 and up, one per split.
TRAIN = ("train_synt", "train_clutter", "train_shift", "train_wrist")
HELD_OUT = ("test", "test_randomized")
#: Held-out splits of the harder scenarios: a recipe scores them when its ``data.held_out`` lists them.
SCENARIO_HELD_OUT = ("test_clutter", "test_shift", "test_wrist")
#: Development splits of the harder scenarios (a recipe renders them, on its clock, when ``data.held_out``
#: lists them; the weight interpolation chooses on them).
SCENARIO_DEV = ("dev_clutter", "dev_shift", "dev_wrist")
#: Every test split: rendered and scored once a release file exists, outside the recipe clock.
TESTS = HELD_OUT + SCENARIO_HELD_OUT


def split(name: str) -> SplitSpec:
    """The spec of split ``name``; a ValueError naming the known splits otherwise."""
    if name not in SPLITS:
        raise ValueError(f"unknown data split {name!r}; the protocol's splits are {sorted(SPLITS)}")
    return SPLITS[name]


def check_disjoint(specs: list[SplitSpec]) -> None:
    """Raise if two splits share a base seed or a folder name (they would share scenes)."""
    for key in ("seed", "name"):
        values = [getattr(s, key) for s in specs]
        repeated = sorted({v for v in values if values.count(v) > 1})
        if repeated:
            raise ValueError(f"data splits must have distinct {key}s; repeated: {repeated}")


check_disjoint(list(SPLITS.values()))
