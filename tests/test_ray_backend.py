"""``--backend ray``: the same records and files as the local backend, resume across backends,
a killed worker retried, and the errors a user meets. One local Ray instance (2 CPUs, 127.0.0.1)
serves the module."""

from __future__ import annotations

import json
import os
import signal
import sys

import psutil
import pytest
import ray

from test_render_dataset import small_config, tree
from ycb_grasp.cli import main
from ycb_grasp.tools import backends
from ycb_grasp.tools.episodes import EpisodeConfig, EstimatorSpec
from ycb_grasp.tools.evaluate import evaluate, run_episodes
from ycb_grasp.tools.render_dataset import render_dataset

CONFIG = EpisodeConfig(objects=("004_sugar_box", "061_foam_brick"), num_objects=(1, 2), seed=300,
                       control_mode="grasp", camera_size=(160, 120))


@pytest.fixture(scope="module")
def ray_instance():
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", logging_level="warning",
             object_store_memory=backends.OBJECT_STORE_BYTES)
    yield ray
    ray.shutdown()


def _comparable(records: list[dict]) -> list[dict]:
    """Records in episode order without the wall-clock latency, which no two runs share."""
    return [{k: v for k, v in r.items() if k != "latency_s"} for r in sorted(records, key=lambda r: r["episode"])]


@pytest.mark.parametrize("spec", [EstimatorSpec("oracle"), EstimatorSpec("noisy", {"sigma_t": 0.02, "seed": 3})],
                         ids=["oracle", "noisy"])
def test_ray_records_equal_local_records(ycb_root, ray_instance, tmp_path, spec):
    local = evaluate(CONFIG, spec, 4, tmp_path / "local", progress=False)
    on_ray = evaluate(CONFIG, spec, 4, tmp_path / "ray", workers=2, backend="ray", progress=False)
    assert _comparable(on_ray) == _comparable(local)
    assert ray.is_initialized()  # the module's instance was used, not shut down


def test_a_run_resumes_across_backends(ycb_root, ray_instance, tmp_path):
    spec = EstimatorSpec("oracle")
    full = evaluate(CONFIG, spec, 5, tmp_path / "full", progress=False)
    evaluate(CONFIG, spec, 2, tmp_path / "mixed", progress=False)
    resumed = evaluate(CONFIG, spec, 5, tmp_path / "mixed", workers=2, backend="ray", resume=True, progress=False)
    lines = (tmp_path / "mixed" / "oracle" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 5 and [json.loads(x)["episode"] for x in lines[:2]] == [0, 1]
    assert _comparable(resumed) == _comparable(full)


def _actor_processes() -> list[psutil.Process]:
    found = []
    for p in psutil.process_iter(["cmdline"]):
        if any("_Actor" in part for part in (p.info["cmdline"] or [])):
            found.append(p)
    return found


def test_a_killed_worker_is_retried_and_its_episode_recorded_once(ycb_root, ray_instance):
    episodes = [CONFIG.episode(i) for i in range(6)]
    records, killed = [], None
    for record in run_episodes(CONFIG, EstimatorSpec("oracle"), episodes, workers=2, backend="ray"):
        records.append(record)
        if killed is None:  # both actors hold a task now: kill one mid-episode
            victims = _actor_processes()
            assert victims, "no Ray actor process found to kill"
            killed = victims[0].pid
            os.kill(killed, signal.SIGKILL)
    assert killed is not None and killed not in [p.pid for p in _actor_processes()]
    assert sorted(r["episode"] for r in records) == list(range(6))  # each once, none lost
    local = list(run_episodes(CONFIG, EstimatorSpec("oracle"), episodes))
    assert _comparable(records) == _comparable(local)


def test_ray_render_dataset_is_byte_identical_and_resumes(ycb_root, ray_instance, tmp_path):
    config = small_config(images=5, images_per_scene=2)  # scenes of 2, 2, 1 images
    render_dataset(tmp_path / "local", config, progressbar=False)
    report = render_dataset(tmp_path / "ray", config, progressbar=False, backend="ray", workers=2)
    assert report.images_rendered == 5 and tree(tmp_path / "ray") == tree(tmp_path / "local")
    render_dataset(tmp_path / "mixed", config, shard=(0, 2), progressbar=False)  # scenes 0 and 2 locally
    again = render_dataset(tmp_path / "mixed", config, progressbar=False, backend="ray", workers=2)
    assert (again.images_rendered, again.images_skipped) == (2, 3)
    assert tree(tmp_path / "mixed") == tree(tmp_path / "local")


def test_backend_errors_name_the_fix(ycb_root, tmp_path, capsys, monkeypatch):
    assert main(["evaluate", "--estimator", "oracle", "--ray-address", "127.0.0.1:1", "--out", str(tmp_path)]) == 2
    assert "--ray-address only applies to --backend ray" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--shard I/N"):
        render_dataset(tmp_path / "x", small_config(), workers=2)
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(RuntimeError, match=r'pip install -e "\.\[ray\]"'):
        backends.import_ray()
