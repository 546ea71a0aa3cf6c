"""``yolopose recipe --out DIR --minutes M``: render, convert the backbone, probe, train the phases,
(a fine-tune: blend with its start), calibrate, convert, evaluate, report. Every step is recorded in
``DIR/recipe.json`` when it ends (:mod:`yolopose.recipe.state`), and training checkpoints as it goes,
so rerunning the command resumes where it stopped.

Folder layout::

    DIR/recipe.json                     settings, plan, step times, curve points, results
    DIR/data/{train_*,dev,val,test,test_randomized}/, models/      the BOP dataset (protocol splits)
    DIR/backbone/<arch>_imagenet.safetensors                        the converted ImageNet weights
    DIR/features/                       cached backbone maps of the training images
    DIR/probe/[only_<phase>/]           the timed iterations the plan is made from (only_<phase>: a
                                        phase that trains part of the network)
    DIR/train/<k>_<phase>/              one run folder per phase (checkpoints, log.jsonl, loss.png)
    DIR/dev/iter_<N>/                   dev evaluations of the curve
    DIR/interpolate/w<W>/, eval/        a fine-tune's blends with its start and their dev reports
    DIR/release/yolopose.{safetensors,json}   the fp16 release file with the calibrated threshold
    DIR/eval/<split>/                   its held-out reports (results.md, BOP CSV)
    DIR/curve.{json,png}, DIR/model_card.{json,md}
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from yolopose.checkpoint_format import latest_checkpoint, resolve_checkpoint
from yolopose.recipe.config import PhaseSpec, RecipeConfig, load_recipe
from yolopose.recipe.plan import Plan, make_plan
from yolopose.recipe.protocol import HELD_OUT, SCENARIO_HELD_OUT, TESTS, split
from yolopose.recipe.render import render_split
from yolopose.recipe.report import machine, mean_training_loss, write_card, write_curve
from yolopose.recipe.state import HEARTBEAT_S, RecipeState, StepTimer

CKPT_EVERY = 200  # iterations between training checkpoints (what an interruption can lose)
LOG_EVERY = 25


@dataclass
class RecipeOptions:
    """``yolopose recipe`` settings: the folder, the budget (minutes, everything included), the recipe."""

    out: Path
    minutes: float
    config: str = "cpu"
    device: str = "cpu"
    progress: bool = True
    init_from: Path | None = None  # a checkpoint whose weights start the first phase (fine-tuning)
    blend_with: Path | None = None  # what the interpolate step blends with and compares to (default: init_from)
    soup_with: tuple[Path, ...] = ()  # further members of the interpolate step's soups (earlier fine-tunes)


class Recipe:
    """One recipe folder; :meth:`run` does whatever its ``recipe.json`` does not record as done."""

    def __init__(self, options: RecipeOptions) -> None:
        if not options.minutes > 0:
            raise ValueError(f"--minutes must be > 0, got {options.minutes}")
        self.options, self.out = options, Path(options.out)
        self.recipe: RecipeConfig = load_recipe(options.config)
        self.init_from = None if options.init_from is None else resolve_checkpoint(options.init_from).resolve()
        if self.recipe.interpolate and self.init_from is None:
            raise ValueError(f"recipe {self.recipe.name} blends its trained weights with the ones it starts from: "
                             "give the checkpoint to fine-tune with --init-from")
        if options.blend_with is not None and not self.recipe.interpolate:
            raise ValueError(f"--blend-with names what an interpolate step blends with; recipe {self.recipe.name} "
                             "has none")
        self.blend_base = (self.init_from if options.blend_with is None
                           else resolve_checkpoint(options.blend_with).resolve())
        soups = self.recipe.interpolate.soups if self.recipe.interpolate else ()
        if options.soup_with and not soups:
            raise ValueError(f"--soup-with names members of an interpolate step's soups; recipe {self.recipe.name} "
                             "has no interpolate.soups")
        if options.soup_with and any(len(v) != len(options.soup_with) + 2 for v in soups):
            raise ValueError(f"recipe {self.recipe.name}'s soups weigh {len(soups[0]) - 2} --soup-with checkpoint(s) "
                             f"beside the base and the trained weights; got {len(options.soup_with)}")
        self.soup_with = tuple(resolve_checkpoint(c).resolve() for c in options.soup_with)
        self.state = RecipeState.open(self.out, {"recipe": self.recipe.to_dict(), "minutes": options.minutes,
                                                 "device": options.device,
                                                 **({"init_from": str(self.init_from)} if self.init_from else {}),
                                                 **({"blend_with": str(self.blend_base)} if options.blend_with else {}),
                                                 **({"soup_with": [str(c) for c in self.soup_with]}
                                                    if self.soup_with else {})})
        self.data = self.out / "data"
        self.release_prefix = self.out / "release" / "yolopose"
        self.weights = self.out / "backbone" / f"{self.recipe.backbone}_imagenet.safetensors"
        self.rotest_weights = self.out / "rotest" / "rotest.safetensors"

    def _say(self, text: str) -> None:
        if self.options.progress:
            print(f"[recipe {self.state.elapsed_s / 60:6.1f} min] {text}", flush=True)

    # --- steps -------------------------------------------------------------------------------
    def render(self) -> None:
        r = self.recipe
        train = r.train_data.split_images(self.options.minutes)
        jobs = [*((name, n, r.train_data.images_per_scene) for name, n in train.items()),
                *((name, n, 1) for name, n in r.held_out.items() if name not in TESTS)]
        for name, images, per_scene in jobs:
            self._render(name, images, per_scene)
        self.state.data["train_images"] = {name: _images_on_disk(self.data / name) for name in train}

    def _render(self, name: str, images: int, per_scene: int = 1) -> None:
        step = f"render_{name}"
        if not self.state.done(step):
            self._say(f"render {images} {name} images")
            with StepTimer(self.state, step, heartbeat_s=HEARTBEAT_S):
                render_split(self.data, split(name), images, self.recipe, per_scene, self.out / "render.log")

    def backbone(self) -> None:
        if self.state.done("backbone"):
            return
        from yolopose.models.backbone_convert import convert_efficientnet_lite

        self._say(f"convert the ImageNet {self.recipe.backbone} weights")
        with StepTimer(self.state, "backbone"):
            convert_efficientnet_lite(self.recipe.backbone, self.weights)

    def rotest(self) -> None:
        """Train RotEst alone on the training splits' annotations (``rotest_steps`` > 0)."""
        r = self.recipe
        if not r.rotest_steps or self.state.done("rotest"):
            return
        from yolopose.engine.options import RotEstPretrainOptions
        from yolopose.engine.rotest_pretrain import pretrain_rotest

        self._say(f"pretrain RotEst: {r.rotest_steps} steps on the training annotations")
        with StepTimer(self.state, "rotest"):
            pretrain_rotest(RotEstPretrainOptions(
                data=[self.data / name for name in r.train_data.mix], out=self.rotest_weights,
                config=r.model_config(r.phases[0]), dev=self.data / "dev", steps=r.rotest_steps, seed=r.seed,
                progress=self.options.progress))

    def _train_options(self, phase: PhaseSpec, out: Path, iters: int, stop_at: int, init_from: Path | None,
                       deadline: float | None = None):
        from yolopose.engine.options import TrainOptions

        r = self.recipe
        resume = latest_checkpoint(out) is not None
        first = phase is r.phases[0] and self.init_from is None  # a fine-tune keeps its checkpoint's RotEst
        return TrainOptions(
            data=[self.data / name for name in r.train_data.mix], out=out, config=r.model_config(phase), iters=iters,
            batch=r.batch, lr=phase.lr, adam_eps=phase.adam_eps, lr_drop_fraction=phase.lr_drop, lr_warmup_iters=phase.warmup_iters(iters),
            ema_decay=phase.ema, train_only=phase.train_only, deadline=deadline, workers=0,
            ckpt_every=min(CKPT_EVERY, iters), keep_checkpoints=2, resume=resume, stop_at=stop_at,
            backbone_weights=self.weights, device=self.options.device, seed=r.seed, augment=False,
            log_every=min(LOG_EVERY, iters), progress=self.options.progress, cache_features=True,
            feature_cache_dir=self.out / "features", init_from=None if resume else init_from,
            rotest_weights=self.rotest_weights if r.rotest_steps and first and not resume else None)

    def _evaluate(self, checkpoint: Path, split_name: str, out: Path, max_images: int | None = None,
                  progress: bool = False) -> dict:
        """Class-mean AUCs of ``checkpoint`` on a split of the recipe's data (report written to ``out``)."""
        from yolopose.engine.evaluate import evaluate
        from yolopose.engine.options import EvalOptions

        return evaluate(EvalOptions(data=self.data, checkpoint=checkpoint, split=split_name, out=out,
                                    device=self.options.device, max_images=max_images,
                                    progress=progress)).table.mean()

    def _dev_eval(self, checkpoint: Path, iteration: int) -> dict:
        return self._evaluate(checkpoint, "dev", self.out / "dev" / f"iter_{iteration:07d}",
                              self.recipe.dev_eval_images)

    def probe(self) -> Plan:
        """Time ``probe_iters`` iterations of the first phase (caching the features), as many of each
        phase that trains other parameters (``train_only``), and one dev evaluation, then plan the
        rest of the budget."""
        if self.state.data["plan"] is not None:
            return Plan.from_dict(self.state.data["plan"])
        from yolopose.engine.train import train

        r, out = self.recipe, self.out / "probe"
        self._say(f"probe: cache the features, time {r.probe_iters} iterations and a dev evaluation")
        with StepTimer(self.state, "probe"):
            last = train(self._train_options(r.phases[0], out, r.probe_iters, r.probe_iters, self.init_from))
            tic = time.monotonic()
            self._dev_eval(last, 0)
            eval_s = time.monotonic() - tic
            rate = _logged_rate(out)
            rates = {r.phases[0].train_only: rate}
            for phase in r.phases:
                if phase.train_only not in rates:
                    part = out / f"only_{phase.name}"
                    train(self._train_options(phase, part, r.probe_iters, r.probe_iters, last))
                    rates[phase.train_only] = _logged_rate(part)
        speeds = tuple(rates[p.train_only] / rate for p in r.phases)
        plan = make_plan(r, self.options.minutes * 60, self.state.elapsed_s, rate, eval_s, speeds=speeds)
        self.state.data["plan"] = plan.to_dict()
        self.state.save()
        self._say(f"plan: {plan.total_iters} iterations ({', '.join(map(str, plan.phase_iters))}) at {rate:.1f} "
                  f"images/s (phase speeds {', '.join(f'{v:.2f}' for v in speeds)}), dev points after "
                  f"{list(plan.curve_at)}")
        return plan

    def train(self, plan: Plan) -> Path:
        """Train every phase in chunks that end at the curve's points; returns the last checkpoint.

        The last phase stops where the budget ends (less the reserve and the curve's evaluations
        left) if a slower host has not left it time for its planned iterations: its learning rate
        schedule stays the planned one, and the curve gets a point where it stopped."""
        from yolopose.engine.run_state import checkpoint_iteration, train_seconds
        from yolopose.engine.train import train

        r, offset, previous = self.recipe, 0, self.init_from
        for k, phase in enumerate(r.phases):
            out = self.out / "train" / f"{k + 1}_{phase.name}"
            if k > 0:
                plan = self._replan(plan, k)
            iters, last_phase = plan.phase_iters[k], k == len(r.phases) - 1
            stops = sorted({c - offset for c in plan.curve_at if offset < c <= offset + iters} | {iters})
            for stop in stops:
                step = f"train_{phase.name}_{stop}"
                if not self.state.done(step) and "deadline_stop" not in self.state.data:
                    self._say(f"train phase {phase.name}: iterations {stop} of {iters}")
                    deadline = self._deadline(plan, offset + stop) if last_phase else None
                    # the chunk's time is its run's training seconds: interrupted processes' included up to
                    # their last checkpoint (a rerun resumes there), only the time after it lost
                    starts = self.state.data.setdefault("chunk_start_s", {})
                    if step not in starts:
                        starts[step] = train_seconds(out)
                        self.state.save()
                    reached = checkpoint_iteration(train(self._train_options(phase, out, iters, stop, previous,
                                                                             deadline)))
                    self.state.finish(step, train_seconds(out) - starts.pop(step))
                    if reached < stop:
                        self.state.data["deadline_stop"] = {"phase": phase.name, "iterations": reached, "planned": iters}
                        self.state.save()
                        self._say(f"the budget ends: phase {phase.name} stops after {reached} of {iters} iterations")
                stopped = self.state.data.get("deadline_stop")
                if stopped is not None and stopped["phase"] == phase.name:
                    self._curve_point(phase, out, offset + stopped["iterations"], offset)
                    break
                if offset + stop in plan.curve_at:
                    self._curve_point(phase, out, offset + stop, offset)
            previous = latest_checkpoint(out)
            offset += iters
        return previous

    def _deadline(self, plan: Plan, chunk_end: int) -> float:
        """The ``time.time()`` at which the budget ends for a chunk of the last phase that ends at
        global iteration ``chunk_end``: the recipe clock's time left, less the reserve and the dev
        evaluations from that chunk's on and the weight interpolation's."""
        points = sum(1 for c in plan.curve_at if c >= chunk_end)
        left = (self.options.minutes * 60 - self.state.elapsed_s - self.recipe.reserve_minutes * 60
                - points * plan.eval_s - self.recipe.interpolation_s(plan.eval_s))
        return time.time() + left

    def trained_iterations(self, plan: Plan) -> list[int]:
        """Iterations each phase trained: the plan's, but the last phase's where the budget stopped it."""
        iters = list(plan.phase_iters)
        stopped = self.state.data.get("deadline_stop")
        if stopped is not None:
            iters[[p.name for p in self.recipe.phases].index(stopped["phase"])] = stopped["iterations"]
        return iters

    def _replan(self, plan: Plan, k: int) -> Plan:
        """Size phases k.. again from the time left and the whole network's training rate so far (once,
        when phase k starts)."""
        replans = self.state.data.setdefault("replans", [])
        if any(entry["phase"] == k for entry in replans):
            return plan
        steps = self.state.data["steps"]
        seconds = sum(v for name, v in steps.items() if name.startswith("train_"))
        rate = plan.whole_network_rate(k, seconds, self.recipe.batch) if seconds > 0 else plan.images_per_s
        plan = make_plan(self.recipe, self.options.minutes * 60, self.state.elapsed_s, rate, plan.eval_s, plan, k)
        replans.append({"phase": k, "images_per_s": round(rate, 2), "elapsed_s": round(self.state.elapsed_s, 1),
                        "phase_iters": list(plan.phase_iters)})
        self.state.data["plan"] = plan.to_dict()
        self.state.save()
        self._say(f"re-plan at {self.recipe.phases[k].name}: {rate:.1f} images/s so far, iterations "
                  f"{', '.join(map(str, plan.phase_iters))}")
        return plan

    def _curve_point(self, phase: PhaseSpec, run: Path, iteration: int, offset: int) -> None:
        """Score the phase's checkpoint at global ``iteration`` on dev (the phase began after ``offset``),
        with the phase's mean training loss since its previous point."""
        step = f"dev_{iteration}"
        if self.state.done(step):
            return
        clock = self.state.elapsed_s
        curve = self.state.data["curve"]
        since = max([e["iteration"] for e in curve if e["phase"] == phase.name], default=offset)
        with StepTimer(self.state, step):
            scores = self._dev_eval(latest_checkpoint(run), iteration)
            loss = mean_training_loss(run, since - offset, iteration - offset)
            curve.append({"iteration": iteration, "images": iteration * self.recipe.batch, "phase": phase.name,
                          "elapsed_s": round(clock, 1), **scores, **({} if loss is None else {"train_loss": loss})})
        write_curve(self.out, self.state.data["curve"], f"recipe {self.recipe.name}, {self.options.minutes:g} min")
        self._say(f"dev after {iteration} iterations: AUC ADD-S {scores['auc_add_s']:.1f}, "
                  f"ADD(-S) {scores['auc_add_or_s']:.1f}")

    def interpolate(self, last: Path) -> Path:
        """The checkpoint to release: ``last``, or with ``interpolate`` the candidate chosen on dev among its
        blends with the init (or ``--blend-with``) and its soups with the ``--soup-with`` checkpoints too
        (:mod:`yolopose.recipe.interpolate`); the scores and the choice go to ``recipe.json``."""
        from yolopose.recipe.interpolate import choose, chosen_label, soup_label, write_blend, write_soup

        spec = self.recipe.interpolate
        if spec is None:
            return last
        folder = self.out / "interpolate"
        # a soup's members beyond the base come from --soup-with: without them, no soup is a candidate
        soups = {soup_label(v): v for v in spec.soups} if self.soup_with else {}
        candidates = {"0": self.blend_base, **{f"{w:g}": last if w == 1 else folder / f"w{w:g}" / "yolopose"
                                               for w in spec.weights},
                      **{label: folder / label / "yolopose" for label in soups}}
        record = self.state.data.setdefault("interpolation", {"base": str(self.blend_base), "scores": {}})
        if not self.state.done("interpolate"):
            self._say(f"interpolate: score {', '.join(candidates)} (0: the base) on {', '.join(spec.splits)}")
            with StepTimer(self.state, "interpolate"):
                for label, path in candidates.items():
                    if path not in (last, self.blend_base) and not path.with_suffix(".json").is_file():
                        if label in soups:
                            write_soup([self.blend_base, *self.soup_with, last], list(soups[label]), path)
                        else:
                            write_blend(self.blend_base, last, float(label), path)
                    row = record["scores"].setdefault(label, {})
                    for name in spec.splits:
                        if name not in row:
                            out = folder / "eval" / (label if label in soups else f"w{label}") / name
                            row[name] = self._evaluate(path, name, out, spec.images)
                            self.state.save()
                chosen = choose({label: record["scores"][label] for label in candidates}, spec.max_drop, base="0")
                record["chosen"] = chosen if chosen in soups else float(chosen)
            chosen = record["chosen"]
            self._say(f"interpolate: release {chosen if isinstance(chosen, str) else f'the blend w = {chosen:g}'}: "
                      + "; ".join(f"{s} {v['auc_add_s']:.1f} / {v['auc_add_or_s']:.1f}"
                                  for s, v in record["scores"][chosen_label(chosen)].items()))
        return candidates[chosen_label(record["chosen"])]

    def release(self, last: Path) -> Path:
        """Calibrate the threshold on ``val`` and write the fp16 release file with it."""
        from yolopose.engine.calibrate import calibrate
        from yolopose.engine.checkpoint import SCORE_THRESHOLD_KEY, convert

        prefix = self.release_prefix
        if not self.state.done("calibrate"):
            self._say("calibrate the score threshold on val")
            with StepTimer(self.state, "calibrate"):
                self.state.data["calibration"] = calibrate(last, self.data, "val", progress=False).to_dict()
        if not self.state.done("convert"):
            threshold = self.state.data["calibration"]["best"]["threshold"]
            with StepTimer(self.state, "convert"):
                prefix.parent.mkdir(parents=True, exist_ok=True)
                convert(last, prefix, fp16=True, metadata={SCORE_THRESHOLD_KEY: threshold,
                                                           "recipe": self.recipe.name})
        return prefix

    def test(self, release: Path) -> dict:
        """Render each test split and score the release file on it once (after the recipe clock stops)."""
        results = self.state.data.setdefault("test", {})
        for name in self.held_out_tests():
            self._render(name, self.recipe.held_out[name])
            step = f"test_{name}"
            if not self.state.done(step):
                self._say(f"evaluate the release file on {name}")
                with StepTimer(self.state, step):
                    results[name] = self._evaluate(release, name, self.out / "eval" / name,
                                                   progress=self.options.progress)
        return results

    def held_out_tests(self) -> list[str]:
        """The test splits this recipe scores: the protocol's two, then the scenario ones it lists."""
        return [*HELD_OUT, *(s for s in SCENARIO_HELD_OUT if s in self.recipe.held_out)]

    def card(self, plan: Plan) -> dict:
        from yolopose.precision import resolve_precision

        r, trained = self.recipe, self.trained_iterations(plan)
        card = {"recipe": r.name, "minutes": self.options.minutes, "elapsed_min": round(self.state.elapsed_s / 60, 2),
                "test_min": round(self.state.test_s / 60, 2),
                "machine": machine(), "precision": resolve_precision("auto", self.options.device),
                "train_images": self.state.data["train_images"], "batch": r.batch, "iterations": sum(trained),
                "images_seen": sum(trained) * r.batch, "mix": dict(r.train_data.mix),
                "phases": [{"name": p.name, "iters": n, **({"planned": m} if n != m else {})}
                           for p, n, m in zip(r.phases, trained, plan.phase_iters)],
                "calibration": self.state.data["calibration"], "test": self.state.data["test"],
                **({"interpolation": self.state.data["interpolation"]} if "interpolation" in self.state.data else {}),
                "curve": self.state.data["curve"], "steps": self.state.data["steps"],
                **({"clock_corrections": self.state.data["clock_corrections"]}
                   if self.state.data.get("clock_corrections") else {}),
                "release": str(self.release_prefix.with_suffix(".safetensors").relative_to(self.out))}
        write_card(self.out, card)
        return card

    def run(self) -> dict:
        """Every step not yet done; returns the model card."""
        self.render()
        self.backbone()
        self.rotest()
        plan = self.probe()
        last = self.train(plan)
        release = self.release(self.interpolate(last))
        self.test(release)
        card = self.card(Plan.from_dict(self.state.data["plan"]))
        self._say(f"done in {card['elapsed_min']:.1f} min: {self.out / 'model_card.md'}")
        return card


def _images_on_disk(split_dir: Path) -> int:
    """The RGB images of a rendered BOP split folder (what training reads, whatever the settings said)."""
    return sum(1 for _ in split_dir.glob("*/rgb/*"))


def _logged_rate(run: Path) -> float:
    """The images/s of a run's last ``log.jsonl`` entry (the mean over its iterations)."""
    lines = [line for line in (run / "log.jsonl").read_text().splitlines() if line.strip()]
    return float(json.loads(lines[-1])["images_per_s"])


def run_recipe(options: RecipeOptions) -> dict:
    """Run (or resume) a recipe folder; returns its model card (:mod:`yolopose.recipe.report`)."""
    return Recipe(options).run()
