"""The benchmark cases of issues 5 and 13 (see ``python -m benchmarks --help``).

Engines: ``simulation.engine: auto`` (the default: the compiled kernel when numba imports) runs
cases 2, 5, 6 and 8; case 1 times both engines explicitly and case 3 the numpy engine (its
per-step floor). Every row says which engine it ran.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.naive import NaiveFirstOrder, naive_mu

Result = dict[str, Any]

# Ten fixed, non-overlapping obstacles in the unit square (case 2).
TEN_OBSTACLES: list[dict[str, Any]] = [
    {"center": c, "radius": r}
    for c, r in [
        ([0.5, 0.5], 0.10),
        ([0.2, 0.3], 0.05),
        ([0.7, 0.2], 0.08),
        ([0.3, 0.8], 0.05),
        ([0.8, 0.75], 0.07),
        ([0.12, 0.62], 0.06),
        ([0.45, 0.12], 0.05),
        ([0.88, 0.45], 0.05),
        ([0.6, 0.9], 0.04),
        ([0.35, 0.5], 0.04),
    ]
]


def stats(samples: list[float]) -> dict[str, float]:
    """Median, quartiles, min and max of a list of timings."""
    a = np.asarray(samples, dtype=float)
    return {
        "median": float(np.median(a)),
        "q1": float(np.percentile(a, 25)),
        "q3": float(np.percentile(a, 75)),
        "min": float(a.min()),
        "max": float(a.max()),
        "repeats": int(a.size),
    }


def _has_kernel_field() -> bool:
    from ergocover.control.first_order import FirstOrderController

    return "kernel" in {f.name for f in dataclasses.fields(FirstOrderController)}


def _numba_available() -> bool:
    try:
        from ergocover.control import _kernels
    except ImportError:  # an older ergocover, without the kernels package
        return False
    return _kernels.unavailable() is None and _has_kernel_field()


def warm_compiled() -> None:
    """Load the compiled kernels (from numba's disk cache) before anything is timed."""
    from ergocover.sim.engine import simulate

    simulate(_prepare("paper-fig3", ["simulation.duration=0.005"]))


def _prepare(name: str, overrides: list[str]) -> Any:
    from ergocover.api import prepare

    return prepare(name, overrides)


def _scenario_problem(data: dict[str, Any]) -> Any:
    from ergocover.io.build import build_problem
    from ergocover.io.loading import scenario_from_dict

    return build_problem(scenario_from_dict(data))


def _fig3_dict(overrides: dict[str, Any]) -> dict[str, Any]:
    from ergocover.io.loading import load_scenario_dict

    data, _, _ = load_scenario_dict("paper-fig3")
    for dotted, value in overrides.items():
        node = data
        keys = dotted.split(".")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return data


def engine_of(problem: Any) -> str:
    """The step kernel a built problem runs (``numba`` / ``numpy``; second order: ``numpy``)."""
    return str(getattr(problem.controller, "kernel", "numpy"))


def time_engine(make_problem: Callable[[], Any], repeats: int, kernel: str | None = None) -> Any:
    """Per-step wall time of :func:`ergocover.sim.engine.simulate` (problem building excluded)."""
    from ergocover.sim.engine import simulate

    samples = []
    steps = 0
    for _ in range(repeats):
        problem = make_problem()
        if kernel is not None and hasattr(problem.controller, "kernel"):
            problem.controller = dataclasses.replace(problem.controller, kernel=kernel)
        steps = problem.scenario.simulation.steps
        t0 = time.perf_counter()
        simulate(problem)
        samples.append((time.perf_counter() - t0) / steps * 1e6)
    return stats(samples), steps


def time_controller(
    make_problem: Callable[[], Any], steps: int, repeats: int, kernel: str | None = None
) -> dict[str, float]:
    """Per-step wall time of the bare loop ``u = ctrl.step(positions=x); x = x + u dt``."""
    samples = []
    for _ in range(repeats):
        problem = make_problem()
        ctrl = problem.controller
        if kernel is not None:
            ctrl = dataclasses.replace(ctrl, kernel=kernel)
        if kernel is None and ctrl.kernel == "numba":
            ctrl.step(positions=problem.initial_positions)  # compile (cached on disk) outside
            ctrl = dataclasses.replace(ctrl)
        x = problem.initial_positions.copy()
        dt = ctrl.dt
        t0 = time.perf_counter()
        for _ in range(steps):
            x = x + ctrl.step(positions=x) * dt
        samples.append((time.perf_counter() - t0) / steps * 1e6)
    return stats(samples)


def time_naive(make_problem: Callable[[], Any], steps: int, repeats: int) -> dict[str, float]:
    """Per-step wall time of the tensor reference on the same problem."""
    samples = []
    for _ in range(repeats):
        problem = make_problem()
        c = problem.controller
        ref = NaiveFirstOrder(c.basis, c.mu, c.u_max, c.dt, problem.obstacles, c.avoidance)
        x = problem.initial_positions.copy()
        t0 = time.perf_counter()
        for _ in range(steps):
            x = x + ref.step(x) * c.dt
        samples.append((time.perf_counter() - t0) / steps * 1e6)
    return stats(samples)


def check_against_naive(make_problem: Callable[[], Any], steps: int = 20) -> float:
    """Largest difference of the controls of the controller and the reference, same states."""
    problem = make_problem()
    c = problem.controller
    ref = NaiveFirstOrder(c.basis, c.mu, c.u_max, c.dt, problem.obstacles, c.avoidance)
    x = problem.initial_positions.copy()
    worst = 0.0
    for _ in range(steps):
        u = c.step(positions=x)
        worst = max(worst, float(np.abs(u - ref.step(x)).max()))
        x = x + u * c.dt
    return worst


def _entry(case: str, name: str, unit: str, timing: dict[str, float], **extra: Any) -> Result:
    out: Result = {"case": case, "name": name, "unit": unit, **timing}
    out.update(extra)
    return out


def _with_ref(entry: Result, ref: dict[str, float]) -> Result:
    entry["reference_median"] = ref["median"]
    entry["reference"] = ref
    entry["speedup"] = ref["median"] / entry["median"]
    return entry


# ---------------------------------------------------------------------------- case 1
def case1(quick: bool) -> list[Result]:
    """paper-fig3, simulation only: 4 agents, 50x50 modes, 5000 steps, 4 obstacles."""
    reps = 3 if quick else 7
    make = lambda: _prepare("paper-fig3", [])  # noqa: E731
    ref_steps = 300 if quick else 1000
    ref = time_naive(make, ref_steps, 3)
    err = check_against_naive(make)
    out = []
    eng, steps = time_engine(make, reps, kernel="numpy")
    out.append(
        _with_ref(
            _entry("1", "paper-fig3 engine (numpy)", "us/step", eng, steps=steps, target=40.0),
            ref,
        )
    )
    out[-1]["max_abs_diff_vs_reference_20_steps"] = err
    bare = time_controller(make, 5000, reps, kernel="numpy")
    out.append(_with_ref(_entry("1", "paper-fig3 controller loop (numpy)", "us/step", bare), ref))
    if _numba_available():
        time_controller(make, 5, 1, kernel="numba")  # compile (cached on disk)
        eng_nb, _ = time_engine(make, reps, kernel="numba")
        out.append(
            _with_ref(_entry("1", "paper-fig3 engine (numba)", "us/step", eng_nb, target=8.0), ref)
        )
        bare_nb = time_controller(make, 5000, reps, kernel="numba")
        out.append(
            _with_ref(_entry("1", "paper-fig3 controller loop (numba)", "us/step", bare_nb), ref)
        )
    else:
        out.append({"case": "1", "name": "paper-fig3 (numba)", "skipped": "numba kernel n/a"})
    return out


# ---------------------------------------------------------------------------- case 2
def case2(quick: bool) -> list[Result]:
    """N = 16, 64, 256, 1024 agents, 50x50 modes, 10 obstacles."""
    out = []
    medians = {}
    warm_compiled()
    for n_agents, steps in ((16, 2000), (64, 1000), (256, 400), (1024, 150)):
        if quick:
            steps = max(steps // 4, 30)
        data = _fig3_dict(
            {
                "agents.positions": None,
                "agents.count": n_agents,
                "obstacles": TEN_OBSTACLES,
                "simulation.duration": steps * 0.001,
                "simulation.record_every": 10,
            }
        )

        def make(d: dict[str, Any] = data) -> Any:
            return _scenario_problem(d)

        kernel = engine_of(make())
        eng, _ = time_engine(make, 3)
        ref_steps = max(3, min(steps, 20000 // n_agents))
        ref = time_naive(make, ref_steps, 1 if n_agents >= 256 else 2)
        e = _with_ref(
            _entry(
                "2",
                f"N={n_agents} agents, 10 obstacles ({kernel})",
                "us/step",
                eng,
                steps=steps,
                engine=kernel,
            ),
            ref,
        )
        if n_agents == 1024:
            e["target"] = 1000.0
        out.append(e)
        medians[n_agents] = eng["median"]
    growth = medians[1024] / medians[256]
    out.append(
        {
            "case": "2",
            "name": "growth t(1024)/t(256)",
            "unit": "ratio",
            "median": growth,
            "target": 4.5,
        }
    )
    return out


# ---------------------------------------------------------------------------- case 3
def case3(quick: bool) -> list[Result]:
    """Modes m = 10, 25, 50, 100 in 2-D and m = 20 in 3-D, 4 agents."""
    out = []
    steps = 500 if quick else 2000
    medians = {}
    for m in (10, 25, 50, 100):
        data = _fig3_dict(
            {
                "basis.modes": m,
                "target.resolution": max(100, m),
                "simulation.duration": steps * 0.001,
            }
        )
        make = lambda d=data: _scenario_problem(d)  # noqa: E731
        eng, _ = time_engine(make, 3, kernel="numpy")
        ref = time_naive(make, max(20, steps // (m * m // 100 + 1)), 2)
        e = _with_ref(_entry("3", f"2-D m={m} ({m * m} modes, numpy)", "us/step", eng), ref)
        if m == 10:
            e["target"] = 25.0  # the numpy per-step floor
        out.append(e)
        medians[m] = eng["median"]
    for lo, hi in ((25, 50), (50, 100)):
        out.append(
            {
                "case": "3",
                "name": f"t(m={hi})/t(m={lo}) vs mode ratio {(hi * hi) / (lo * lo):g}",
                "unit": "ratio",
                "median": medians[hi] / medians[lo],
                "target": (hi * hi) / (lo * lo),
            }
        )
    data3 = {
        "name": "bench-3d",
        "domain": {"lengths": [1.0, 1.0, 1.0]},
        "basis": {"modes": 20},
        "target": {"resolution": 40},
        "agents": {
            "positions": [[0.1, 0.1, 0.1], [0.9, 0.2, 0.5], [0.3, 0.8, 0.7], [0.6, 0.6, 0.1]]
        },
        "obstacles": [
            {"center": [0.5, 0.5, 0.5], "radius": 0.15},
            {"center": [0.2, 0.7, 0.3], "radius": 0.1},
            {"center": [0.8, 0.3, 0.8], "radius": 0.1},
            {"center": [0.3, 0.2, 0.7], "radius": 0.08},
        ],
        "simulation": {"dt": 0.001, "duration": steps * 0.001},
    }
    make3 = lambda: _scenario_problem(data3)  # noqa: E731
    eng3, _ = time_engine(make3, 3, kernel="numpy")
    ref3 = time_naive(make3, 50, 2)
    out.append(_with_ref(_entry("3", "3-D m=20 (8000 modes, numpy)", "us/step", eng3), ref3))
    return out


# ---------------------------------------------------------------------------- case 4
def case4(quick: bool) -> list[Result]:
    """mu_k of a 1024x1024 grid (2-D, 50 modes) and a 128^3 grid (3-D, 20 modes)."""
    from ergocover.core.basis import FourierBasis
    from ergocover.core.densities import mu_from_grid
    from ergocover.core.domain import Domain

    out = []
    rng = np.random.default_rng(0)
    for shape, modes, target in (((1024, 1024), 50, 0.2), ((128, 128, 128), 20, None)):
        basis = FourierBasis(Domain((1.0,) * len(shape)), modes)
        grid = rng.random(shape)
        samples = []
        for _ in range(3 if quick else 7):
            t0 = time.perf_counter()
            mu = mu_from_grid(grid, basis)
            samples.append(time.perf_counter() - t0)
        ref_samples = []
        for _ in range(2):
            t0 = time.perf_counter()
            mu_ref = naive_mu(grid, basis)
            ref_samples.append(time.perf_counter() - t0)
        e = _with_ref(
            _entry("4", f"mu_k of {'x'.join(map(str, shape))} grid", "s", stats(samples)),
            stats(ref_samples),
        )
        e["max_abs_diff_vs_reference"] = float(np.abs(mu - mu_ref).max())
        if target is not None:
            e["target"] = target
        out.append(e)
    return out


# ---------------------------------------------------------------------------- case 5
def case5(quick: bool) -> list[Result]:
    """The whole command ``ergocover run paper-fig3 --quiet --out DIR --force``, plots included."""
    samples = []
    env = dict(os.environ, MPLBACKEND="Agg")
    for _ in range(1 if quick else 3):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "ergocover", "run", "paper-fig3", "--quiet"]
            cmd += ["--out", str(Path(tmp) / "out"), "--force"]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            samples.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                return [
                    {
                        "case": "5",
                        "name": "ergocover run paper-fig3",
                        "error": proc.stderr[-500:],
                    }
                ]
    return [_entry("5", "ergocover run paper-fig3 (CLI, plots)", "s", stats(samples), target=3.0)]


# ---------------------------------------------------------------------------- case 6
def case6(quick: bool) -> list[Result]:
    """Second-order paper-fig7 (both engines) and moving-obstacle paper-dynamic."""
    from ergocover.io.loading import builtin_names

    out: list[Result] = []
    names = builtin_names()
    for name in ("paper-fig7", "paper-dynamic"):
        if name not in names:
            out.append({"case": "6", "name": name, "skipped": "scenario does not exist yet"})
            continue
        # paper-fig7 (second order) on both engines: the compiled step and blocks, and numpy
        kernels: tuple[str | None, ...] = (None,)
        if name == "paper-fig7" and _numba_available():
            kernels = ("numba", "numpy")
        for kernel in kernels:
            try:
                make = lambda n=name: _prepare(n, ["simulation.duration=0.5"] if quick else [])  # noqa: E731
                eng, steps = time_engine(make, 1 if quick else 3, kernel=kernel)
            except Exception as err:  # a scenario of another issue may not run yet
                out.append({"case": "6", "name": name, "skipped": f"{type(err).__name__}: {err}"})
                continue
            label = f"{name} engine" + ("" if kernel is None else f" ({kernel})")
            out.append(_entry("6", label, "us/step", eng, steps=steps))
    return out


# ---------------------------------------------------------------------------- case 7
# Runs in a fresh interpreter so that its peak RSS is its own. VmHWM is the peak RSS of this
# process image; ru_maxrss also keeps the parent's peak at fork time on Linux.
_HWM = """
def hwm():
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
"""

_LONG_SCRIPT = (
    _HWM
    + """
import json, sys, tempfile, time
from pathlib import Path
from ergocover.api import prepare
from ergocover.sim.engine import Simulation, StopFlag
from ergocover.sim.records import RECORDS
from ergocover.sim.results import CHECKPOINT, save_checkpoint
run_steps = int(sys.argv[1])
# planned for 20,000 s = 2e7 steps (what sizes the records); runs the first run_steps of them
p = prepare("paper-fig3", ["simulation.duration=20000", "simulation.force=true"])
base = hwm()
tmp = Path(tempfile.mkdtemp())
t0 = time.perf_counter()
sim = Simulation(p, tmp / RECORDS)  # records stream to disk, as `ergocover run` does
init_s = time.perf_counter() - t0
after_init = hwm()
flag = StopFlag()
marks = []
def progress(done, total, t, phi):
    marks.append((done, time.perf_counter()))
    if done >= run_steps:
        flag.stop = True
t0 = time.perf_counter()
sim.run(progress=progress, stop=flag, progress_every=max(run_steps // 8, 1))
wall = time.perf_counter() - t0
save_checkpoint(tmp, sim.state())
ckpt = (tmp / CHECKPOINT).stat().st_size
state = sum(v.nbytes for v in sim.state().values())
records = sum(f.stat().st_size for f in (tmp / RECORDS).glob("*.npy"))
# steady: us/step early (after the first eighth: compilation, caches) and at the end
q = max(len(marks) // 4, 1)
def rate(a, b):
    return (b[1] - a[1]) / max(b[0] - a[0], 1) * 1e6
first = rate(marks[0], marks[q]) if len(marks) > q else wall / max(sim.done, 1) * 1e6
last = rate(marks[-q - 1], marks[-1]) if len(marks) > q else first
print(json.dumps(dict(base=base, after_init=after_init, peak=hwm(), init_s=init_s, wall=wall,
    steps=sim.done, planned=sim.steps, every=sim.every, ckpt=ckpt, state=state, records=records,
    first=first, last=last, kernel=getattr(p.controller, "kernel", "numpy"))))
"""
)


def case7(quick: bool, long_steps: int | None = None, full: bool = False) -> list[Result]:
    """A run planned for 2e7 steps (paper-fig3, 20,000 s): peak RSS, checkpoint, steady step.

    Runs the first 200,000 steps (20,000 with ``--quick``, ``long_steps`` if given, all 2e7
    with ``full``): the memory of a streamed run does not depend on how far it got.
    """
    steps = 20_000_000 if full else (long_steps or (20_000 if quick else 200_000))
    proc = subprocess.run(
        [sys.executable, "-c", _LONG_SCRIPT, str(steps)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        return [{"case": "7", "name": "2e7-step run", "error": proc.stderr[-500:]}]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    ran = f"{r['steps']:,} of {r['planned']:,} steps"
    note = "" if r["steps"] == r["planned"] else "shortened, the full run: --long"
    common = {"engine": r["kernel"], "steps": r["steps"], "note": note}
    return [
        {
            "case": "7",
            "name": f"peak RSS, paper-fig3 planned for 2e7 steps ({ran})",
            "unit": "MB",
            "median": r["peak"],
            "rss_before_run_mb": r["base"],
            "rss_after_init_mb": r["after_init"],
            "init_s": r["init_s"],
            "record_every": r["every"],
            "records_mb": r["records"] / 2**20,
            "target": 300.0,
            **common,
        },
        {
            "case": "7",
            "name": "checkpoint of that run",
            "unit": "MB",
            "median": r["ckpt"] / 2**20,
            "state_mb": r["state"] / 2**20,
            "target": 1.0,
            **common,
        },
        {
            "case": "7",
            "name": "that run: us/step at the end / early on",
            "unit": "ratio",
            "median": r["last"] / r["first"],
            "early_us_per_step": r["first"],
            "end_us_per_step": r["last"],
            "us_per_step": r["wall"] / max(r["steps"], 1) * 1e6,
            "target": 1.25,
            **common,
        },
    ]


# ---------------------------------------------------------------------------- case 8
def many_agents_world(n: int, steps: int) -> dict[str, Any]:
    """The scenario of case 8 (and ``tools/profile_many.py``) for ``n`` agents and ``steps``.

    The figure-3 scenario scaled to the density of case 2 at N = 1024 (1000 agents per unit
    area), with the ten obstacles of case 2 scaled with the domain, recording every step.
    """
    from ergocover.io.loading import load_scenario_dict

    side = float(np.sqrt(n / 1000.0))
    data, _, _ = load_scenario_dict("paper-fig3")
    data["domain"] = {"lengths": [side, side]}
    data["agents"].update({"positions": None, "count": n})
    data["obstacles"] = [
        {"center": [c * side for c in o["center"]], "radius": o["radius"] * side}
        for o in TEN_OBSTACLES
    ]
    data["simulation"].update({"duration": steps * 0.001, "record_every": 1})
    return data


_MANY_SCRIPT = (
    _HWM
    + """
import json, sys, tempfile, time
import numpy as np
from pathlib import Path
from benchmarks.cases import many_agents_world
from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict
from ergocover.sim.engine import Simulation
from ergocover.sim.records import RECORDS
n, steps = int(sys.argv[1]), int(sys.argv[2])
data = many_agents_world(n, steps)
t0 = time.perf_counter()
p = build_problem(scenario_from_dict(data))
build_s = time.perf_counter() - t0
after_build = hwm()
tmp = Path(tempfile.mkdtemp())
sim = Simulation(p, tmp / RECORDS)
t0, c0 = time.perf_counter(), time.process_time()
sim.run()
run_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
res = sim.result()
print(json.dumps(dict(build_s=build_s, run_s=run_s, cpu_s=cpu_s, after_build=after_build,
    peak=hwm(),
    steps=sim.done, kernel=getattr(p.controller, "kernel", "numpy"),
    min_agent=res.summary["min_agent_distance"], inside=res.summary["samples_inside_obstacles"])))
"""
)


def case8(quick: bool) -> list[Result]:
    """100,000 first-order agents, 10 obstacles, 50x50 modes, 100 steps (10 with --quick)."""
    n, steps = 100_000, (10 if quick else 100)
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    proc = subprocess.run(
        [sys.executable, "-c", _MANY_SCRIPT, str(n), str(steps)],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )
    if proc.returncode != 0:
        return [{"case": "8", "name": f"{n:,} agents", "error": proc.stderr[-500:]}]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    common = {
        "engine": r["kernel"],
        "steps": r["steps"],
        "build_s": r["build_s"],
        "reference": "n/a: the naive step holds N x K x n = 4 GB tensors",
        "note": "" if steps == 100 else "10 steps, scaled to 100",
    }
    return [
        {
            "case": "8",
            "name": f"{n:,} agents, 100 steps ({r['kernel']})",
            "unit": "s",
            "median": r["run_s"] * 100 / r["steps"],
            "us_per_step": r["run_s"] / r["steps"] * 1e6,
            "cpu_s_per_100_steps": r["cpu_s"] * 100 / r["steps"],
            "target": 60.0,
            **common,
        },
        {
            "case": "8",
            "name": f"{n:,} agents: peak RSS",
            "unit": "MB",
            "median": r["peak"],
            "rss_after_build_mb": r["after_build"],
            "target": 2048.0,
            **common,
        },
    ]


# ---------------------------------------------------------------------------- case 9
def _cold_env(cache: str) -> dict[str, str]:
    # an empty numba cache: the command starts as on a machine that never compiled
    return {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONUNBUFFERED": "1"}


def _first_step(scenario: str) -> float:
    """Seconds from the command's start to the end of its first step, with an empty cache."""
    with tempfile.TemporaryDirectory() as tmp:
        dt = _prepare(scenario, []).scenario.simulation.dt
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "ergocover", "run", scenario, "--no-plots", "-q", "--out",
             f"{tmp}/run", "--set", f"simulation.duration={dt}"],
            env=_cold_env(f"{tmp}/cache"), check=True, capture_output=True,
        )  # fmt: skip
        return time.perf_counter() - t0


def _ctrl_c_delay(scenario: str, after: float) -> float:
    """Seconds from a SIGINT sent ``after`` s into the first run's compile to the exit."""
    import signal

    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen(
            [sys.executable, "-m", "ergocover", "run", scenario, "--no-plots", "--out",
             f"{tmp}/run"],
            env=_cold_env(f"{tmp}/cache"), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
            text=True,
        )  # fmt: skip
        assert proc.stderr is not None
        while "compiling the numba kernels" not in proc.stderr.readline():
            pass
        time.sleep(after)
        t0 = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        proc.communicate()
        return time.perf_counter() - t0


def case9(quick: bool) -> list[Result]:
    """The first run on a machine: an empty numba cache, to the first step; Ctrl-C meanwhile."""
    if not _numba_available():
        return [{"case": "9", "name": "first run", "skipped": "numba kernel n/a"}]
    out: list[Result] = []
    for scenario in ("paper-fig3",) if quick else ("paper-fig3", "paper-fig7"):
        first = stats([_first_step(scenario)])
        out.append(_entry("9", f"{scenario} first run to its first step", "s", first, target=30.0))
    delays = [_ctrl_c_delay("paper-fig3", after) for after in ((2.0,) if quick else (2.0, 10.0))]
    out.append(_entry("9", "Ctrl-C while compiling, to the exit", "s", stats(delays), target=1.0))
    return out


CASES: dict[str, Callable[[bool], list[Result]]] = {
    "1": case1,
    "2": case2,
    "3": case3,
    "4": case4,
    "5": case5,
    "6": case6,
    "8": case8,
    "9": case9,
}
