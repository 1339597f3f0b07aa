"""Result files: atomic writes, round trips, output errors."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import IO

import numpy as np
import pytest

import ergocover
from ergocover.core.domain import Domain
from ergocover.core.errors import OutputError
from ergocover.sim.results import Result, atomic_write, load_result, save_result
from ergocover.sim.summary import Summary


def test_roundtrip(tmp_path: Path) -> None:
    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"])
    save_result(res, tmp_path / "r")
    back = load_result(tmp_path / "r")
    for k, v in res.arrays().items():
        np.testing.assert_array_equal(getattr(back, k), v, err_msg=k)
    assert back.summary["steps_completed"] == 50
    assert back.summary["min_clearance"] == pytest.approx(res.summary["min_clearance"])
    with pytest.raises(OutputError, match="--force"):
        save_result(res, tmp_path / "r")
    save_result(res, tmp_path / "r", force=True)


def test_atomic_write_leaves_no_partial_file(tmp_path: Path) -> None:
    target = tmp_path / "x.bin"
    target.write_bytes(b"old")

    def boom(fh: IO[bytes]) -> None:
        fh.write(b"partial")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        atomic_write(target, boom)
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["x.bin"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_dir(tmp_path: Path) -> None:
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.01"])
    with pytest.raises(OutputError, match="cannot write"):
        save_result(res, d / "sub")


def test_output_path_is_a_file(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.01"])
    with pytest.raises(OutputError, match="not a directory"):
        save_result(res, f)


def test_load_missing(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match=r"no result\.npz"):
        load_result(tmp_path)


# ---------------------------------------------------------------------------- the Result API
FIRST_ORDER_KEYS = [
    "scenario",
    "ergocover_version",
    "complete",
    "dynamics",
    "basis",
    "basis_modes",
    "n_agents",
    "n_agents_total",
    "n_obstacles",
    "moving_obstacles",
    "steps_completed",
    "steps_planned",
    "dt",
    "t_final",
    "phi_final",
    "phi_at",
    "loglog_slope",
    "min_clearance",
    "samples_inside_obstacles",
    "samples_outside_domain",
    "failed_inside_obstacles",
    "max_control_norm",
    "control_bound",
    "safety_filter_acted",
    "safety_filter_held",
    "fallback_directions",
    "cornered",
    "stuck_events",
    "escape_steps",
    "agent_keepout",
    "min_agent_distance",
    "samples_below_agent_keepout",
    "pair_filter_acted",
    "pair_filter_held",
    "pair_conflicts",
    "join_delays",
    "wall_time_s",
    "time_per_step_us",
]
# what ergocover.run adds after the engine's figures (sim.coverage.with_coverage)
COVERAGE_KEYS = ["sensor_radius", "coverage_final", "t_cov50", "t_cov90", "coverage_thinning"]
SECOND_ORDER_EXTRA = [
    "max_speed",
    "speed_cap",
    "force_cuts",
    "speed_caps",
    "tracking_steps",
    "max_force_requested",
    "s_star",
]


def test_result_knows_domain_obstacles_and_dt(tmp_path: Path) -> None:
    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"])
    assert res.domain == Domain((1.0, 1.0))
    assert res.dt == 0.001 and res.ndim == 2 and res.name == "paper-fig3"
    np.testing.assert_array_equal(res.obstacle_radii, [0.1, 0.05, 0.08, 0.05])
    np.testing.assert_array_equal(res.obstacle_margins, [0.01] * 4)
    assert res.obstacle_centers.shape == (51, 4, 2)
    out = res.save(tmp_path / "r")
    assert out == tmp_path / "r"
    with pytest.raises(OutputError, match="--force"):
        res.save(out)
    res.save(out, force=True)
    back = load_result(out)
    # read back from scenario.yaml and summary.json
    assert back.domain == res.domain and back.dt == res.dt
    np.testing.assert_array_equal(back.obstacle_margins, res.obstacle_margins)
    assert back.summary == Summary.from_dict(json.loads((out / "summary.json").read_text()))
    assert back.summary.to_dict().keys() == res.summary.to_dict().keys()


def test_3d_and_margins_from_the_scenario(tmp_path: Path) -> None:
    res = ergocover.run(
        "paper-fig3",
        overrides=[
            "domain.lengths=[1.0, 2.0, 1.5]",
            "agents.positions=[[0.1, 0.1, 0.1], [0.9, 1.9, 1.4]]",
            "obstacles=[{center: [0.5, 1.0, 0.7], radius: 0.2, margin: 0.03}]",
            "basis.modes=8",
            "target.resolution=16",
            "simulation.duration=0.02",
        ],
    )
    assert res.domain == Domain((1.0, 2.0, 1.5)) and res.ndim == 3
    np.testing.assert_array_equal(res.obstacle_margins, [0.03])
    back = load_result(res.save(tmp_path / "r3"))
    assert back.domain == Domain((1.0, 2.0, 1.5))
    np.testing.assert_array_equal(back.obstacle_margins, [0.03])


def test_summary_is_typed_and_writes_the_same_json(tmp_path: Path) -> None:
    first = ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"])
    second = ergocover.run("paper-fig7", overrides=["simulation.duration=0.05"])
    for res, keys in (
        (first, FIRST_ORDER_KEYS + COVERAGE_KEYS),
        (second, FIRST_ORDER_KEYS + SECOND_ORDER_EXTRA + COVERAGE_KEYS),
    ):
        s = res.summary
        assert isinstance(s, Summary)
        assert list(s.to_dict()) == keys
        assert s.complete is True
        assert s.steps_completed == s.steps_planned == round(0.05 / res.dt) == len(res.t) - 1
        assert s["steps_completed"] == s.steps_completed  # dict-style reading still works
        assert s.get("no such key", "dflt") == "dflt" and "phi_at" in s
        out = res.save(tmp_path / s.scenario)
        written = json.loads((out / "summary.json").read_text())
        assert list(written) == keys
        # exactly the values the engine computed (NaN written as null)
        for key, value in s.to_dict().items():
            if isinstance(value, float) and not np.isfinite(value):
                assert written[key] is None, key
            elif isinstance(value, tuple):
                assert written[key] == list(value), key
            else:
                assert written[key] == value, key
        # and the file reads back to an equal object, and writes back to the same text
        again = Summary.from_dict(written)
        assert again.to_dict().keys() == s.to_dict().keys()
        assert again.phi_final == s.phi_final and again.min_clearance == s.min_clearance
        assert json.dumps(Summary.from_dict(written).to_dict(), indent=2) == json.dumps(
            written, indent=2
        )
    assert second.summary.s_star is not None and len(second.summary.s_star) == 4
    assert first.summary.max_speed is None and "max_speed" not in first.summary


def test_summary_team_figures_keep_their_types() -> None:
    # the team-safety figures are numbers, not the strings of unknown typed keys
    s = Summary.from_dict(
        {
            "agent_keepout": 0.02,
            "min_agent_distance": 0.0375,
            "samples_below_agent_keepout": 3,
            "pair_filter_acted": 12,
            "pair_filter_held": 5,
            "pair_conflicts": 1,
            "join_delays": 2,
        }
    )
    assert s.agent_keepout == 0.02 and s.min_agent_distance == 0.0375
    assert (s.samples_below_agent_keepout, s.pair_filter_acted, s.pair_filter_held) == (3, 12, 5)
    assert (s.pair_conflicts, s.join_delays) == (1, 2)
    assert s["pair_conflicts"] > 0 and isinstance(s["join_delays"], int)
    assert Summary.from_dict({"min_agent_distance": None}).min_agent_distance is None


def test_old_summary_json_reads() -> None:
    old = {  # as written before n_agents_total, moving_obstacles, cornered and escape_steps
        "scenario": "paper-fig3",
        "complete": False,
        "n_agents": 4,
        "steps_completed": 300,
        "steps_planned": 5000,
        "dt": 0.001,
        "phi_final": None,
        "loglog_slope": None,
        "min_clearance": None,
        "phi_at": {"0.5": 0.01},
        "a_future_key": [1, 2],
    }
    s = Summary.from_dict(old)
    assert s.complete is False and s.n_agents == 4 and s.n_agents_total == 0
    assert np.isnan(s.phi_final) and np.isnan(s.loglog_slope) and s.min_clearance is None
    assert s.cornered == 0 and s.escape_steps == 0 and s.phi_at == {"0.5": 0.01}
    assert s.extra == {"a_future_key": [1, 2]} and s.to_dict()["a_future_key"] == [1, 2]
    assert s.status == "PARTIAL RUN: 300 of 5000 steps"
    # a Result given the old dictionary converts it
    res = Result(
        t=np.zeros(1),
        positions=np.zeros((1, 1, 2)),
        controls=np.zeros((0, 1, 2)),
        phi=np.full(1, np.nan),
        obstacle_centers=np.zeros((1, 0, 2)),
        obstacle_radii=np.zeros(0),
        clearance=np.full(1, np.inf),
        summary=old,  # type: ignore[arg-type]
    )
    assert isinstance(res.summary, Summary) and res.dt == 0.001
    assert res.domain is None  # no scenario text: unknown, and plotting says so
    with pytest.raises(OutputError, match=r"no readable scenario\.yaml"):
        res.plot_snapshots()


def test_result_methods_draw_and_animate(tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    from ergocover.viz.animation import AnimationInfo
    from ergocover.viz.figures import MetricArtists, SnapshotArtists

    res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"])
    fig, ax = plt.subplots()
    drawn = res.plot_metric(ax=ax)
    assert isinstance(drawn, MetricArtists) and drawn.ax is ax and drawn.line in ax.lines
    np.testing.assert_array_equal(drawn.line.get_xdata(), res.t[1:])
    plt.close(fig)
    fig, axes = plt.subplots(1, 2)
    snaps = res.plot_snapshots(axes=axes, times=[0.0, 0.05])
    assert isinstance(snaps, SnapshotArtists) and snaps.figure is fig
    assert [row[0].ax for row in snaps.panels] == list(axes)
    assert [row[0].index for row in snaps.panels] == [0, 50]
    plt.close(fig)
    info = res.animate(tmp_path / "a.gif", fps=5, duration=1.0, size=200)
    assert isinstance(info, AnimationInfo) and info.frames == 5 and info.path.exists()


def test_sim_reaches_viz_and_io_only_through_the_registry() -> None:
    """sim never imports viz or io.saved (the layers contract); Result methods still work in a
    fresh interpreter without importing either first."""
    sim_dir = Path(ergocover.__file__).parent / "sim"
    for module in sim_dir.glob("*.py"):
        for node in ast.walk(ast.parse(module.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert not name.startswith(("ergocover.viz", "ergocover.io.saved")), module
    # the registry is the one allowed late binding of the math layers: one import_module call
    late = [
        (m.name, line)
        for m in sim_dir.glob("*.py")
        for line in m.read_text().splitlines()
        if "importlib.import_module(" in line
    ]
    assert [name for name, _ in late] == ["results.py"], late
    code = (
        "import sys, numpy as np\n"
        "from ergocover.sim.results import Result\n"
        "assert 'ergocover.viz' not in sys.modules and 'matplotlib' not in sys.modules\n"
        "r = Result(t=np.array([0.0, 1.0]), positions=np.full((2, 1, 2), 0.5),\n"
        "    controls=np.zeros((1, 1, 2)), phi=np.array([np.nan, 0.1]),\n"
        "    obstacle_centers=np.zeros((2, 0, 2)), obstacle_radii=np.zeros(0),\n"
        "    clearance=np.full(2, np.inf), scenario_yaml='domain: {lengths: [2.0, 1.0]}')\n"
        "assert r.domain.lengths == (2.0, 1.0)\n"
        "a = r.plot_metric()\n"
        "assert 'ergocover.viz' in sys.modules and a.line.get_xdata().tolist() == [1.0]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
