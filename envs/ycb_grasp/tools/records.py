"""Run folders and their episode records (``<out>/<label>/``): ``run.json`` (the estimator and episode
configuration; a resume refuses a different one) and ``episodes.jsonl`` (one record per finished
episode, :mod:`ycb_grasp.tools.episodes` lists its fields; appended and flushed as it ends; an interrupted run keeps every finished record, and a
kill mid-write leaves at most one cut-off last line, which a resume drops).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

RECORDS, RUN_FILE = "episodes.jsonl", "run.json"


def plan_name(scenario: str, target_visibility_below: float | None = None) -> str:
    """``scenario``, or ``<scenario>-visib<V>`` for episodes screened to targets less than V visible
    (:mod:`ycb_grasp.tools.screening`): the name of a run folder's scenario level and of its leaderboard table."""
    return scenario if target_visibility_below is None else f"{scenario}-visib{target_visibility_below:g}"


def load_records(path: str | os.PathLike, repair: bool = False) -> list[dict[str, Any]]:
    """Read an ``episodes.jsonl``; with ``repair``, rewrite the file for appending: drop a cut-off last
    line, and end a complete last record that lacks its newline with one.

    Raises:
        ValueError: on a malformed line other than the last, or a repeated (object, seed) pair.
    """
    path = Path(path)
    if not path.is_file():
        return []
    text = path.read_text()
    lines = text.splitlines()
    records = []
    for n, line in enumerate(lines, 1):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as err:
            last = n == len(lines)
            if not (repair and last):
                raise ValueError(f"{path}:{n}: not a JSON record ({err}); "
                                 + ("a run killed mid-write leaves such a last line: resume with --resume"
                                    if last else "the file is corrupt; delete the line or the file")) from err
    if repair and text and (len(records) < len(lines) or not text.endswith("\n")):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(f"{ln}\n" for ln in lines[:len(records)]))
        os.replace(tmp, path)
    seen: set[tuple] = set()
    for r in records:
        key = record_key(r)
        if key in seen:
            raise ValueError(f"{path}: episode {key} is recorded twice")
        seen.add(key)
    return records


def record_key(record: dict[str, Any]) -> tuple:
    """What identifies an episode: (object, seed) for pick episodes, (scene, ordering, seed) for clear ones."""
    if "scene" in record:
        return ("scene", record["scene"], record["ordering"], record["seed"])
    return (record["object"], record["seed"])


def prepare_run(run_dir: Path, run_info: dict[str, Any], resume: bool) -> list[dict[str, Any]]:
    """Create or check ``run_dir``; returns the records already there (resume)."""
    records_path, run_file = run_dir / RECORDS, run_dir / RUN_FILE
    existing = records_path.is_file() and records_path.stat().st_size > 0
    if existing and not resume:
        raise ValueError(f"{records_path} already holds episodes; pass --resume to continue that run, "
                         "or choose another --out")
    if run_file.is_file():
        before = json.loads(run_file.read_text())
        if resume and before != run_info:
            diff = sorted(k for k in set(before) | set(run_info) if before.get(k) != run_info.get(k))
            raise ValueError(f"{run_file} was written for a different run ({', '.join(diff)} differ: "
                             f"{ {k: before.get(k) for k in diff} } there vs { {k: run_info.get(k) for k in diff} } now); "
                             "resume with the same settings or choose another --out")
    run_dir.mkdir(parents=True, exist_ok=True)
    run_file.write_text(json.dumps(run_info, indent=2))
    return load_records(records_path, repair=True)
