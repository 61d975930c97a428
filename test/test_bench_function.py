"""scripts/bench_function.py: the suite runs end to end (quick, stand-in detector), the table
and the heat table come out of the runs, and the run-folder mode writes what an agent run has."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "bench_function.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_function", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quick_suite_runs_and_prints_the_table(tmp_path):
    runs = tmp_path / "runs.json"
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--detector", "truth", "--no-save",
         "--scenarios", "one_person", "empty_room", "--policies", "default", "search", "raster",
         "--duration", "6", "--workers", "1", "--runs-file", str(runs)],
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    lines = [x for x in out.stdout.splitlines() if x.startswith("| one_person")]
    assert [x.split("|")[2].strip() for x in lines] == ["default", "search", "raster"]
    assert [x.split("|")[3].strip() for x in lines[:2]] == ["1/1", "1/1"]  # the planner found
    saved = json.loads(runs.read_text())
    assert len(saved["runs"]) == 6
    assert {r["same_as"] for r in saved["runs"]} <= {"default", "search", "raster"}


def test_runs_with_the_same_settings_are_one_run(bench):
    job = {"scenario": "walker", "policy": "search", "seed": 1, "duration": 30.0}
    again = {**job, "params": ("aif_planner.mode:=search",)}  # what search sets anyway
    assert bench.same_run_key(job) == bench.same_run_key(again)
    assert bench.same_run_key(job) != bench.same_run_key({**job, "policy": "track"})
    assert bench.same_run_key(job) != bench.same_run_key({**job, "seed": 2})


def run(scenario, policy, seed, found_at, centred, refind=()):
    people = {} if found_at is False else {
        "p": {"appeared_s": 0.0, "first_detected_s": found_at, "time_to_find_s": found_at,
              "in_view_s": 1.0, "losses": len(refind) + (found_at is not None),
              "refound": len(refind), "refind_s": list(refind)},
    }  # fmt: skip
    behaviour = {"people": people, "people_found": int(found_at is not None) if people else 0,
                 "people_total": len(people), "boxes_moving": 3, "ghost_boxes": 2,
                 "false_boxes_still": 0, "saccades_per_min": 10.0, "longest_hold_s": 4.0,
                 "ceiling_fraction": 0.25}  # fmt: skip
    return {"scenario": scenario, "policy": policy, "seed": seed, "duration": 30.0,
            "in_view": 0.5 if people else None, "centred": centred if people else None,
            "coverage": 1.0, "perception_hz": 14.3, "behaviour": behaviour,
            "stats": {"wall_s": 1.0}}  # fmt: skip


def test_summary_rows_and_heat_table(bench, tmp_path):
    runs = [
        run("walker", "track", 0, 2.0, 0.8, [1.0]),
        run("walker", "track", 1, None, 0.0),
        run("walker", "raster", 0, 18.0, 0.1, [3.0, 5.0]),
        run("empty_room", "raster", 0, False, None),
    ]
    rows = bench.summarise(runs, ["walker", "empty_room"], ["track", "raster"])
    by = {(r["scenario"], r["policy"]): r for r in rows}
    track = by["walker", "track"]
    assert track["found"] == "1/2" and track["centred"] == 0.4
    # the person seed 1 never found counts the whole 30 s run: median of 2 and 30
    assert track["find_s"] == 16.0
    assert track["lost"] == 1 and track["refind_s"] == 1.0
    assert track["ghosts_per_min"] == pytest.approx(4.0)  # 2 boxes in 0.5 min
    assert by["walker", "raster"]["refind_s"] == 4.0
    assert by["empty_room", "raster"]["found"] == "-"
    png = bench.plot_heat(rows, tmp_path / "function.png", bench.SCENARIOS, list(bench.POLICIES))
    assert png.stat().st_size > 1000


def test_targets_compare_the_default_with_the_better_baseline(bench):
    def row(sc, pol, find_s, centred, found=1.0, hold=2.0, ghosts=0.0):
        return dict(scenario=sc, policy=pol, find_s=find_s, centred=centred,
                    found_fraction=found, longest_hold_s=hold, ghosts_per_min=ghosts)  # fmt: skip

    rows = [
        row("walker", "default", 2.0, 0.96), row("walker", "raster", 18.0, 0.1),
        row("walker", "centre_on_detection", 6.0, 0.97),
        row("two_far_apart", "default", 30.0, 0.49, found=0.5),
        row("two_far_apart", "centre_on_detection", 30.5, 0.48, found=0.5),
        row("empty_room", "default", None, None, hold=50.0, ghosts=0.5),
    ]  # fmt: skip
    met = {name: ok for name, ok, _ in bench.check_targets(rows)}
    # better on finding, worse on centring than centre_on_detection: missed
    assert met["walker: default at least as good as the better baseline"] is False
    assert met["two_far_apart: default at least as good as the better baseline"] is True
    assert met["strictly better on at least one scenario"] is True
    assert met["walker: the walker centred >= 0.95"] is True
    assert met["two_far_apart: both found"] is False
    assert met["empty_room: keeps patrolling (no hold over 5 s)"] is False
    assert met["ghost boxes 0"] is False
    assert met["far_corner: found within 15 s"] is None  # not in the rows


def test_run_dir_writes_a_run_folder(tmp_path):
    subprocess.run(
        [sys.executable, str(SCRIPT), "--run-dir", str(tmp_path / "run"), "--scenario",
         "one_person", "--policy", "track", "--duration", "8", "--detector",
         "truth", "--video"],
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["targets"]["person_0"]["first_detected_s"] is not None
    assert m["behaviour"]["people_found"] == 1 and m["closed_loop"]["policy"] == "track"
    assert (tmp_path / "run" / "summary.png").exists()
    assert m["video"] and (tmp_path / "run" / m["video"]).stat().st_size > 10_000


def test_agent_figures_count_from_the_first_frame(bench):
    targets = {
        "p": {"class": "person", "first_detected_s": 4.5, "centred_fraction": 0.2},
        "cup": {"class": "cup", "first_detected_s": None, "centred_fraction": 0},
    }
    m = {"first_frame_s": 3.0, "last_frame_s": 43.0, "targets": targets}
    a = bench.agent_figures(m)
    assert a == {"found": {"p": True}, "find_s": {"p": 1.5}, "centred": 0.2, "camera_s": 40.0,
                 "first_frame_s": 3.0}  # fmt: skip
    # the camera's first frame came 2 s before the monitor's: the scenario clock counts
    late = bench.agent_figures({**m, "scene_start_s": 1.0})
    assert late["find_s"] == {"p": 3.5} and late["camera_s"] == 42.0
    slow = {"rates_hz": {"perception": 5.0, "camera": 15.0},
            "latency": {"image_to_detection_ms": {"median": 300.0}}}  # fmt: skip
    assert bench.loop_timing_like(slow) == {"detector_s": 0.2}
    fast = {"rates_hz": {"perception": 15.0, "camera": 15.0},
            "latency": {"image_to_detection_ms": {"median": 80.0}}}  # fmt: skip
    assert bench.loop_timing_like(fast) == {"detector_s": 0.06}


def test_an_agent_run_mixed_with_another_graph_is_not_used(bench):
    own = {"rates_hz": {"camera": 15.0}}
    assert bench.plausible_agent_run(own, {"camera_s": 38.0}, 40.0)
    assert not bench.plausible_agent_run({"rates_hz": {"camera": 22.1}}, {"camera_s": 38.0}, 40.0)
    assert not bench.plausible_agent_run(own, {"camera_s": 6e5}, 40.0)  # a replayed old bag
