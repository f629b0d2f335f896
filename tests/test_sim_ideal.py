import json
import warnings

from tc_robot.cli import main

warnings.filterwarnings("ignore", category=RuntimeWarning)

KEYS = {
    "accessible_cells",
    "visited_cells",
    "coverage",
    "area_coverage",
    "path_length_m",
    "lower_bound_m",
    "ratio",
    "cable_crossings",
    "max_payout_m",
    "cable_length_m",
    "over_tension_events",
    "collisions",
    "returned_to_base",
    "sim_time_s",
}


def test_sim_ideal_prints_summary_then_referee_json(capsys):
    assert main(["sim", "small-room", "--ideal"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("world small-room: planner tc")
    rep = json.loads(lines[-1])
    assert KEYS <= rep.keys()
    assert rep["coverage"] == 1.0 and rep["cable_crossings"] == 0 and rep["returned_to_base"]


def test_sim_ideal_json_only_and_other_planners(capsys):
    for planner in ("greedy", "offline"):
        assert main(["sim", "small-room", "--ideal", "--planner", planner, "--json"]) == 0
        lines = capsys.readouterr().out.strip().splitlines()
        assert len(lines) == 1
        assert json.loads(lines[0])["visited_cells"] == json.loads(lines[0])["accessible_cells"]


def test_sim_events_are_json_lines(capsys):
    assert main(["sim", "paper-experiment", "--ideal", "--json", "--events"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    events = [json.loads(x) for x in lines[:-1]]
    assert events[-1]["kind"] == "done"
    assert {"extract", "travel", "sense"} <= {e["kind"] for e in events}


def test_sim_of_an_unknown_world_is_refused_with_a_clear_error(capsys):
    assert main(["sim", "no-such-world"]) == 2
    assert "no-such-world" in capsys.readouterr().out


def test_full_stack_sim_prints_the_referee_last_and_writes_a_replayable_log(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    assert main(["sim", "small-room", "--noise", "none", "--log", str(log)]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["coverage"] >= 0.99 and rep["cable_crossings"] == 0 and rep["returned_to_base"]
    assert main(["replay", str(log), "--check"]) == 0


def test_bench_coverage_on_a_directory(tmp_path, capsys):
    (tmp_path / "tiny.toml").write_text(
        'name = "tiny"\ncell_size = 0.34\ncable_length = 2.04\ngrid = """\n......\n..#...\n.S....\n"""\n'
    )
    assert main(["bench", "coverage", "--worlds", str(tmp_path), "--only-dir"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert any(line.startswith("tiny") for line in lines)
    summary = json.loads(lines[-1])
    assert summary["worlds"] == 1 and summary["tc_min_coverage"] == 1.0
    assert {"tc_mean_ratio", "tc_max_ratio", "offline_mean_ratio", "greedy_mean_ratio"} <= summary.keys()


def test_bench_coverage_on_random_worlds_compares_tc_with_greedy(capsys):
    from tc_robot.emulator.ideal import run_ideal
    from tc_robot.world.random_worlds import random_world

    assert main(["bench", "coverage", "--only-dir", "--random", "3", "--random-seed", "7"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-2].startswith("random worlds (3, seeds 7-9, kinds cycle)")
    summary = json.loads(lines[-1])
    worlds = [random_world(7, "room"), random_world(8, "boxes"), random_world(9, "polygons")]
    tc = sum(run_ideal(w, "tc").report["ratio"] for w in worlds) / 3
    assert summary["random_worlds"] == 3 and summary["random_tc_failures"] == 0
    assert summary["random_tc_mean_ratio"] == round(tc, 4)


def test_bench_fullstack_runs_the_seeds_asked_for_and_counts_the_runs_that_pass(capsys):
    args = ["bench", "fullstack", "--worlds", "small-room", "--seeds", "1", "--first-seed", "3", "--no-log"]
    assert main(args) == 0
    out = capsys.readouterr().out.strip().splitlines()
    (row,) = [line for line in out if line.startswith("small-room")]
    assert row.split()[1] == "3"  # the seed run is the first one asked for
    summary = json.loads(out[-1])
    assert summary["runs"] == 1
    ok = summary["min_coverage"] >= 0.995 and summary["all_returned"]
    ok = ok and summary["cable_crossings"] == 0 and summary["over_tension_events"] == 0
    assert summary["passed"] == int(ok)
