"""``ycb-grasp leaderboard`` (ycb_grasp.tools.leaderboard) on synthetic run folders.

Seeded random records for two scenarios (``pick`` runs at ``<out>/<label>/`` in the old layout without a
scenario field, ``clutter`` runs at ``<out>/clutter/<label>/`` with ``target_visib_fract``), nine estimators
in shuffled creation order, two tiny VP9 replay videos and a tolerance folder. The Markdown is checked against
statistics computed here by hand (Wilson interval from its formula, oracle ratio on the shared episodes, failure
counts); the HTML page is opened in headless Chromium (skipped only where Chromium is not installed; CI installs
it): every table with its rows and values as shown, every image and video loaded, a deleted plot reported on the
page, no external URL, and a screenshot that is not blank.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from ycb_grasp.cli import main
from ycb_grasp.tools.leaderboard import write_leaderboard

OBJECTS = ("003_cracker_box", "006_mustard_bottle", "025_mug", "035_power_drill", "061_foam_brick")
CAUSES = ("missed", "no_grasp", "unreachable", "collision", "pose_off", "slip", "out_of_range", "not_lifted")
# (folder, label, estimator name, kwargs, success probability, episodes); created in this (shuffled) order
PICK = [
    ("zeta-est", "zeta-est", "zeta-est", {}, 0.5, 20),
    ("noisy_t20mm_r5deg_m0", "noisy_t20mm_r5deg_m0", "noisy", {"sigma_t": 0.02, "sigma_r": 5.0, "miss_rate": 0.0}, 0.5, 20),
    ("yolopose-epnp", "yolopose-epnp", "yolopose-epnp", {}, 0.6, 20),
    ("oracle", "oracle", "oracle", {}, 0.95, 20),
    ("yolopose-noplane", "yolopose-noplane", "yolopose", {"support_plane": False}, 0.8, 20),
    ("noisy_t5mm_r5deg_m0", "noisy_t5mm_r5deg_m0", "noisy", {"sigma_t": 0.005, "sigma_r": 5.0, "miss_rate": 0.0}, 0.9, 20),
    ("alpha-est", "alpha-est", "alpha-est", {}, 0.3, 20),
    ("yolopose", "yolopose", "yolopose", {}, 0.85, 14),  # fewer episodes: its oracle ratio is on 14
    ("noisy_t10mm_r5deg_m0", "noisy_t10mm_r5deg_m0", "noisy", {"sigma_t": 0.01, "sigma_r": 5.0, "miss_rate": 0.0}, 0.8, 20),
]
PICK_ORDER = ["oracle", "noisy_t5mm_r5deg_m0", "noisy_t10mm_r5deg_m0", "noisy_t20mm_r5deg_m0", "yolopose",
              "yolopose-noplane", "yolopose-epnp", "alpha-est", "zeta-est"]
CLUTTER = [("plugin-x", "plugin-x", "plugin-x", {}, 0.4, 16), ("yolopose", "yolopose", "yolopose", {}, 0.6, 16),
           ("oracle", "oracle", "oracle", {}, 0.9, 16)]
CLUTTER_ORDER = ["oracle", "yolopose", "plugin-x"]
Z95 = 1.959963984540054
# the documented column order of failure causes (docs/leaderboard.md)
CAUSE_COLUMNS = ("missed", "no_grasp", "unreachable", "collision", "pose_off", "slip", "physics_error", "out_of_range",
                 "not_lifted")


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval (%), from its formula."""
    p = k / n
    denom = 1.0 + Z95 ** 2 / n
    centre = (p + Z95 ** 2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95 ** 2 / (4 * n ** 2)) / denom
    return 100.0 * (centre - half), 100.0 * (centre + half)


def make_records(rng: np.random.Generator, label: str, p_success: float, n: int, scenario: str | None) -> list[dict]:
    recs = []
    for i in range(n):
        detected = bool(rng.random() > 0.1)
        success = detected and bool(rng.random() < p_success)
        failure = None if success else ("missed" if not detected else str(rng.choice(CAUSES[1:])))
        add = float(rng.uniform(0.001, 0.05)) if detected else None
        r = {"object": OBJECTS[i % len(OBJECTS)], "obj_id": i % len(OBJECTS) + 1, "seed": i, "episode": i,
             "estimator": label, "num_objects": int(rng.integers(1, 6)), "detected": detected, "add": add,
             "add_s": None if add is None else add * float(rng.uniform(0.3, 1.0)),
             "latency_s": float(rng.uniform(0.0005, 0.03)), "success": success, "failure": failure,
             "steps": 40, "lift": 0.1 if success else 0.0, "detail": ""}
        if scenario is not None:
            r["scenario"] = scenario
            r["target_visib_fract"] = float(rng.uniform(0.2, 1.0))
        recs.append(r)
    return recs


def write_video(path: Path, seed: int) -> bool:
    """A 10-frame 64x48 VP9 MP4 (a moving bar); False where OpenCV cannot encode VP9."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"vp09"), 10, (64, 48))
    if not writer.isOpened():
        path.write_bytes(b"not a video")
        return False
    for i in range(10):
        frame = np.full((48, 64, 3), 40 * seed, np.uint8)
        frame[:, 6 * i:6 * i + 6] = 255
        writer.write(frame)
    writer.release()
    return path.stat().st_size > 0


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """The evaluation folder and every run's records by (scenario, label)."""
    out = tmp_path_factory.mktemp("lb") / "eval"
    rng = np.random.default_rng(20)
    records, playable = {}, True
    for scenario, specs, base in (("pick", PICK, out), ("clutter", CLUTTER, out / "clutter")):
        for folder, label, name, kwargs, p, n in specs:
            run_dir = base / folder
            run_dir.mkdir(parents=True)
            config = {"objects": list(OBJECTS), "num_objects": None, "seed": 0, "control_mode": "ee_delta",
                      "camera_size": [640, 480], "render_settings": "fast"}
            if scenario != "pick":
                config["scenario"] = scenario
            (run_dir / "run.json").write_text(json.dumps({"label": label, "estimator": {"name": name, "kwargs": kwargs},
                                                          "episode_config": config}))
            recs = make_records(rng, label, p, n, None if scenario == "pick" else scenario)
            (run_dir / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
            records[scenario, label] = recs
    playable &= write_video(out / "oracle" / "videos" / "episode_0000.mp4", 1)
    playable &= write_video(out / "clutter" / "yolopose" / "videos" / "episode_0003.mp4", 2)
    empty = out / "started-not-finished"  # a run.json without episodes is no run
    empty.mkdir()
    (empty / "run.json").write_text(json.dumps({"label": "x", "estimator": {"name": "oracle", "kwargs": {}},
                                                "episode_config": {}}))
    (empty / "episodes.jsonl").write_text("")
    tol = out / "tolerance"
    tol.mkdir()
    (tol / "tolerance.md").write_text("| sigma_t (mm) | success % |\n|---:|---:|\n| 5 | 95.0 |\n| 10 | 81.0 |\n")
    (tol / "tolerance.json").write_text(json.dumps({"sigma_t_mm": [5, 10], "success": [0.95, 0.81]}))
    from ycb_grasp.tools.report import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([5, 10], [95, 81])
    fig.savefig(tol / "tolerance.png", dpi=50)
    plt.close(fig)
    board = write_leaderboard(out)
    return {"out": out, "records": records, "board": board, "playable": playable}


def markdown_tables(text: str) -> dict[str, list[list[list[str]]]]:
    """scenario -> its tables, each a list of rows of cells (header first, separator dropped)."""
    tables: dict[str, list] = {}
    for section in re.split(r"^## Scenario `", text, flags=re.M)[1:]:
        name = section.split("`", 1)[0]
        current: list | None = None
        tables[name] = []
        for line in section.splitlines():
            if line.startswith("|"):
                if current is None:
                    current = []
                    tables[name].append(current)
                if not line.startswith("|---"):
                    current.append([c.strip() for c in line.strip("|").split(" | ")])
            else:
                current = None
    return tables


def numbers(cell: str) -> list[float]:
    return [float(x) for x in re.findall(r"\d+(?:\.\d+)?", cell)]


def expected_rows(records: dict, scenario: str, order: list[str]) -> dict[str, dict]:
    oracle = {(r["object"], r["seed"]): r["success"] for r in records[scenario, "oracle"]}
    rows = {}
    for label in order:
        recs = records[scenario, label]
        n, k = len(recs), sum(r["success"] for r in recs)
        shared = [r for r in recs if (r["object"], r["seed"]) in oracle]
        ratio = sum(r["success"] for r in shared) / sum(oracle[r["object"], r["seed"]] for r in shared)
        adds = [r["add"] * 1000 for r in recs if r["add"] is not None]
        rows[label] = {"n": n, "k": k, "rate": 100.0 * k / n, "ci": wilson(k, n), "ratio": ratio, "shared": len(shared),
                       "detected": 100.0 * sum(r["detected"] for r in recs) / n, "add": float(np.median(adds)),
                       "lat_mean": 1000 * float(np.mean([r["latency_s"] for r in recs])),
                       "lat_median": 1000 * float(np.median([r["latency_s"] for r in recs])),
                       "failures": {c: sum(r["failure"] == c for r in recs) for c in CAUSES}}
    return rows


@pytest.mark.parametrize("scenario, order", [("pick", PICK_ORDER), ("clutter", CLUTTER_ORDER)])
def test_markdown_matches_hand_computed_statistics(runs, scenario, order):
    tables = markdown_tables((runs["out"] / "leaderboard.md").read_text())
    assert list(tables) == ["pick", "clutter"]
    header, *rows = tables[scenario][0]
    assert [r[0] for r in rows] == order, "rows out of order (oracle, noisy by sigma, yolopose variants, plugins)"
    assert header[:8] == ["Run", "Episodes", "Success % (95 % CI)", "x oracle", "Detected %", "Median ADD (mm)",
                          "Median ADD-S (mm)", "Latency mean / median (ms)"]
    expected = expected_rows(runs["records"], scenario, order)
    seen_causes = {c for e in expected.values() for c, v in e["failures"].items() if v}
    assert header[8:] == [c for c in CAUSE_COLUMNS if c in seen_causes], "one column per cause seen, in order"
    for row in rows:
        e = expected[row[0]]
        assert int(row[1]) == e["n"]
        rate, lo, hi = numbers(row[2])
        assert rate == pytest.approx(e["rate"], abs=0.051)
        assert (lo, hi) == pytest.approx(e["ci"], abs=0.051), f"{row[0]}: Wilson interval {row[2]} != {e['ci']}"
        assert numbers(row[3])[0] == pytest.approx(e["ratio"], abs=0.0051)
        assert ("(on " in row[3]) == (e["shared"] != e["n"])
        assert float(row[4]) == pytest.approx(e["detected"], abs=0.051)
        assert float(row[5]) == pytest.approx(e["add"], abs=0.051)
        assert numbers(row[7]) == pytest.approx([e["lat_mean"], e["lat_median"]], abs=0.051)
        for cause, cell in zip(header[8:], row[8:]):
            assert int(cell) == e["failures"][cause], f"{row[0]}: {cause}"
    if scenario == "pick":  # no target_visib_fract in the pick runs: no visibility table
        assert len(tables[scenario]) == 1
    else:
        vis_header, *vis_rows = tables[scenario][1]
        assert vis_header == ["Run", "< 0.5", "0.5-0.9", ">= 0.9"]
        for row in vis_rows:
            recs = runs["records"][scenario, row[0]]
            for (lo_edge, hi_edge), cell in zip(((0, 0.5), (0.5, 0.9), (0.9, 1.01)), row[1:]):
                b = [r for r in recs if lo_edge <= r["target_visib_fract"] < hi_edge]
                k = sum(r["success"] for r in b)
                assert cell.startswith(f"{k}/{len(b)}: ")
                assert numbers(cell.split(": ")[1])[1:] == pytest.approx(wilson(k, len(b)), abs=0.051)


def test_files_json_and_tolerance(runs):
    out, board = runs["out"], runs["board"]
    assert board["files"] == ["leaderboard.md", "leaderboard.json", "leaderboard_pick.png", "leaderboard_clutter.png",
                              "leaderboard.html"]
    for name in board["files"]:
        assert (out / name).stat().st_size > 0
    data = json.loads((out / "leaderboard.json").read_text())
    assert [t["scenario"] for t in data["scenarios"]] == ["pick", "clutter"]
    assert all(r["path"] != "started-not-finished" for t in data["scenarios"] for r in t["runs"])
    clutter = data["scenarios"][1]
    assert [r["path"] for r in clutter["runs"]] == ["clutter/oracle", "clutter/yolopose", "clutter/plugin-x"]
    assert clutter["runs"][1]["videos"][0]["path"] == "clutter/yolopose/videos/episode_0003.mp4"
    assert data["tolerance"]["files"] == ["tolerance.json", "tolerance.png", "tolerance.md"]
    assert data["tolerance"]["png"] == "tolerance/tolerance.png"
    md = (out / "leaderboard.md").read_text()
    assert "| 10 | 81.0 |" in md and "![tolerance](tolerance/tolerance.png)" in md


def test_bad_input_and_cli(runs, tmp_path, capsys):
    with pytest.raises(ValueError, match="holds no evaluation runs"):
        write_leaderboard(tmp_path)
    with pytest.raises(ValueError, match="is not a folder"):
        write_leaderboard(tmp_path / "nowhere")
    bad = tmp_path / "bad" / "oracle"
    bad.mkdir(parents=True)
    (bad / "run.json").write_text(json.dumps({"label": "oracle", "estimator": {"name": "oracle", "kwargs": {}},
                                              "episode_config": {}}))
    (bad / "episodes.jsonl").write_text(json.dumps({"object": "025_mug", "seed": 0}) + "\n")
    with pytest.raises(ValueError, match=r"episodes.jsonl:1: record lacks detected, add"):
        write_leaderboard(tmp_path / "bad")
    assert main(["leaderboard", str(tmp_path / "bad")]) == 2
    assert "record lacks" in capsys.readouterr().err
    assert main(["leaderboard", str(runs["out"]), "--tolerance", str(tmp_path / "no-tolerance")]) == 2
    assert "tolerance folder" in capsys.readouterr().err
    copy = tmp_path / "copy"
    shutil.copytree(runs["out"] / "clutter", copy)  # scenario runs one level deep, tolerance from elsewhere
    assert main(["leaderboard", str(copy), "--tolerance", str(runs["out"] / "tolerance")]) == 0
    printed = capsys.readouterr().out
    assert "## Scenario `clutter`" in printed and "## Scenario `pick`" not in printed
    assert (copy / "leaderboard_tolerance.png").is_file()
    assert 'src="leaderboard_tolerance.png"' in (copy / "leaderboard.html").read_text()


# ---------------------------------------------------------------------- the page in a browser
class PageParser(HTMLParser):
    """Tables (by class and data-scenario, rows of cell texts), images, videos and every src / href."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[dict] = []
        self.imgs: list[dict] = []
        self.videos: list[dict] = []
        self.urls: list[str] = []
        self.missing = 0
        self.root: dict = {}
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.urls += [a[k] for k in ("src", "href") if a.get(k)]
        if tag == "html":
            self.root = a
        elif tag == "table":
            self.tables.append({"class": a.get("class"), "scenario": a.get("data-scenario"), "rows": []})
        elif tag == "tr" and self.tables:
            self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "img":
            self.imgs.append(a)
        elif tag == "video":
            self.videos.append(a)
        if "missing" in (a.get("class") or "").split():
            self.missing += 1

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1]["rows"][-1].append(" ".join("".join(self._cell).split()))
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def browse(page: Path, profile: Path, *args: str) -> str:
    cmd = [chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", f"--user-data-dir={profile}",
           "--virtual-time-budget=5000", *args, page.as_uri()]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def dom(page: Path, profile: Path) -> PageParser:
    parser = PageParser()
    parser.feed(browse(page, profile, "--dump-dom"))
    return parser


@pytest.mark.skipif(chromium() is None, reason="Chromium is not installed (CI installs Debian's chromium in .ci/run)")
def test_page_in_headless_chromium(runs, tmp_path):
    from PIL import Image

    out = tmp_path / "eval"
    shutil.copytree(runs["out"], out)
    page = out / "leaderboard.html"
    parsed = dom(page, tmp_path / "profile")
    md = markdown_tables((out / "leaderboard.md").read_text())
    main_tables = [t for t in parsed.tables if t["class"] == "leaderboard"]
    assert [t["scenario"] for t in main_tables] == ["pick", "clutter"]
    for t in main_tables:  # what a reader sees is what the Markdown says, row by row
        assert len(t["rows"]) == 1 + len(PICK_ORDER if t["scenario"] == "pick" else CLUTTER_ORDER)
        assert t["rows"] == md[t["scenario"]][0]
    visibility = [t for t in parsed.tables if t["class"] == "visibility"]
    assert [t["scenario"] for t in visibility] == ["clutter"] and visibility[0]["rows"] == md["clutter"][1]
    tolerance_table = [t for t in parsed.tables if t["class"] is None]
    assert tolerance_table and tolerance_table[0]["rows"][2] == ["10", "81.0"]
    assert [i["src"] for i in parsed.imgs] == ["leaderboard_pick.png", "leaderboard_clutter.png", "tolerance/tolerance.png"]
    assert parsed.root.get("data-images-loaded") == "3/3", "an image did not load"
    assert parsed.missing == 0
    assert [v["src"] for v in parsed.videos] == ["oracle/videos/episode_0000.mp4",
                                                 "clutter/yolopose/videos/episode_0003.mp4"]
    if runs["playable"]:
        assert parsed.root.get("data-videos-ready") == "2/2", "a replay video did not load"
    assert not [u for u in parsed.urls if re.match(r"[a-z]+:", u)], "the page must not link outside its folder"

    shot = tmp_path / "shot.png"
    browse(page, tmp_path / "profile", "--window-size=1280,1600", f"--screenshot={shot}")
    pixels = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert pixels.shape == (1600, 1280)
    assert (pixels < 200).mean() > 0.02 and pixels.std() > 20, "the screenshot is blank"

    (out / "leaderboard_clutter.png").unlink()  # a lost plot is reported on the page, as a reader would notice
    broken = dom(page, tmp_path / "profile")
    assert broken.root.get("data-images-loaded") == "2/3" and broken.missing == 1
