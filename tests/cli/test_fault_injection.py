"""Fault injection: what a crash leaves behind, and what damaged files give.

1. **Kills.** The real command (``run``, ``run --force``, ``run --resume``, ``plot``,
   ``animate``) is killed with SIGKILL at a random moment. Every file it writes must then be the
   previous complete file or the new complete file, never a torn one: each file present is
   parsed completely by an independent reader (zip CRCs and every array, JSON, YAML, every
   pixel of a PNG, every frame of a GIF or MP4).
2. **Damaged inputs.** Every file the tool reads (``result.npz``, ``summary.json``, the result's
   ``scenario.yaml``, ``checkpoint.npz``, scenario files given to ``run``/``validate``, density
   maps ``.npy``/``.png``) is replaced by a truncated, empty, wrong-type (another kind of file,
   or the right format with arrays of the wrong shape or type), bit-flipped or random-byte
   version. Hypothesis drives the loaders in-process for the bulk of the examples; a sample
   goes through the real CLI. Each must end in one clear message (an ``ErgocoverError``; exit
   code 2), never a traceback.

The default run is small (10 kills, 56 damaged files in-process and 7 through the CLI);
``pytest --slow -s`` runs the deep version too (240 kills after 6 timed complete runs, 560
damaged files in-process and 70 through the CLI) and prints the counts.
"""

from __future__ import annotations

import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image, ImageSequence

import ergocover
from ergocover.api import check_run_memory, prepare
from ergocover.cli._files import domain_lengths
from ergocover.core.errors import ErgocoverError
from ergocover.sim.engine import Simulation, StopFlag
from ergocover.sim.results import (
    load_checkpoint,
    load_result,
    load_summary,
    save_checkpoint,
    save_result,
)
from ergocover.viz.animation import render_animation, video_available
from ergocover.viz.figures import plot_all

CLI = [sys.executable, "-m", "ergocover"]
OVERRIDES = ["simulation.duration=1", "simulation.checkpoint_every=50"]
RUN_ARGS = [*(a for o in OVERRIDES for a in ("--set", o)), "-q"]
WRITTEN = (
    "result.npz",
    "summary.json",
    "scenario.yaml",
    "checkpoint.npz",
    "snapshots.png",
    "metric.png",
    "animation.gif",
    "animation.mp4",
)
FAST_KILLS, DEEP_KILLS = 10, 240
# How long each command takes on the 2-core development machine (start-up included): kills land
# uniformly in [0, 1.1 x this]. (The deep run measures these on the machine it runs on.)
HORIZON = {"run": 3.5, "resume": 3.0, "plot": 2.8, "animate-gif": 2.8, "animate-mp4": 2.8}
# ... and how long after its first write into the folder it ends
WRITING = {"run": 1.5, "resume": 1.5, "plot": 1.0, "animate-gif": 1.0, "animate-mp4": 1.0}
FAST_PER_KIND, DEEP_PER_KIND = 8, 80
FAST_CLI_PER_KIND, DEEP_CLI_PER_KIND = 1, 10

# a small scenario that builds in milliseconds (scenario files and density maps)
SMALL_SCENARIO = """\
name: small
agents: {positions: [[0.1, 0.1], [0.9, 0.9]], u_max: 5.0}
obstacles: [{center: [0.5, 0.5], radius: 0.1}]
basis: {modes: 8}
target: {resolution: 16}
simulation: {dt: 0.001, duration: 0.01}
"""


def cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False
    )


# --------------------------------------------------------------------------- templates
def _density_scenario(name: str) -> str:
    return SMALL_SCENARIO.replace(
        "target: {resolution: 16}",
        f"target: {{resolution: 16, density: {{kind: image, path: {name}}}}}",
    )


class Templates(dict[str, Any]):
    """The templates, with a short repr (hypothesis prints the arguments of a failing case)."""

    def __repr__(self) -> str:
        return "<templates>"


@pytest.fixture(scope="module")
def templates(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A complete result folder (with figures and animations), a partial one with its
    checkpoint, and the good bytes of every file the tool reads."""
    root = tmp_path_factory.mktemp("templates")
    complete = root / "complete"
    # built in-process (the kills below run the real command): result files, figures and
    # animations exactly as `ergocover run` and `ergocover animate` write them
    result = ergocover.run("paper-fig3", overrides=OVERRIDES)
    save_result(result, complete)
    domain_lengths(complete)  # the saved scenario.yaml is readable
    plot_all(result, complete)
    for fmt in ("gif", "mp4") if video_available() else ("gif",):
        render_animation(result, complete, duration=1, fmt=fmt)
    # a partial run with its checkpoint, as an interrupted `ergocover run` leaves it
    partial = root / "partial"
    sim = Simulation(prepare("paper-fig3", OVERRIDES))
    flag = StopFlag()

    def stop_half(done: int, total: int, t: float, phi: float) -> None:
        flag.stop = done >= total // 2

    sim.run(progress=stop_half, stop=flag, progress_every=50)
    save_result(sim.result(), partial)
    save_checkpoint(partial, sim.state())
    problem = prepare(partial / "scenario.yaml")
    like = Simulation(prepare(partial / "scenario.yaml")).state()
    # density maps and scenario files
    files = root / "inputs"
    files.mkdir()
    buf = io.BytesIO()
    np.save(buf, np.linspace(0.1, 1.0, 256).reshape(16, 16))
    npy = buf.getvalue()
    buf = io.BytesIO()
    Image.fromarray((np.arange(256).reshape(16, 16)).astype(np.uint8)).save(buf, format="PNG")
    png = buf.getvalue()
    good = {
        "result.npz": (complete / "result.npz").read_bytes(),
        "summary.json": (complete / "summary.json").read_bytes(),
        "scenario.yaml": (complete / "scenario.yaml").read_bytes(),
        "checkpoint.npz": (partial / "checkpoint.npz").read_bytes(),
        "scenario file": SMALL_SCENARIO.encode(),
        "density.npy": npy,
        "density.png": png,
    }
    donors = [*good.values(), (complete / "animation.gif").read_bytes()[:4096]]
    if (complete / "animation.mp4").exists():
        donors.append((complete / "animation.mp4").read_bytes()[:4096])
    return Templates(
        root=root,
        complete=complete,
        partial=partial,
        good=good,
        donors=donors,
        problem=problem,
        like=like,
    )


# --------------------------------------------------------------------------- 1. kills
def check_whole(path: Path) -> None:
    """Parse ``path`` completely with a reader independent of ergocover; raise if torn."""
    name = path.name
    if name.endswith(".npz"):
        with zipfile.ZipFile(path) as z:
            assert z.testzip() is None, "bad CRC"
        with np.load(path, allow_pickle=False) as d:
            assert d.files
            for k in d.files:
                np.asarray(d[k])
    elif name.endswith(".json"):
        assert isinstance(json.loads(path.read_text()), dict)
    elif name.endswith(".yaml"):
        data = yaml.safe_load(path.read_text())
        assert isinstance(data, dict) and "domain" in data and "simulation" in data
    elif name.endswith(".png"):
        with Image.open(path) as im:
            im.load()
            assert im.size[0] > 100
    elif name.endswith(".gif"):
        with Image.open(path) as im:
            frames = 0
            for frame in ImageSequence.Iterator(im):
                frame.load()
                frames += 1
            assert frames >= 1
    elif name.endswith(".mp4"):
        import imageio_ffmpeg

        reader = imageio_ffmpeg.read_frames(str(path))
        meta = next(reader)
        frames = sum(1 for _ in reader)
        assert frames >= 1 and meta["size"][0] > 100
    else:
        raise AssertionError(f"unexpected file {name}")


COMMANDS: dict[str, tuple[list[str], str | None]] = {
    "run": (["run", "paper-fig3", "--out", "{d}", *RUN_ARGS], None),
    "run --force": (["run", "paper-fig3", "--out", "{d}", "--force", *RUN_ARGS], "complete"),
    "resume": (["run", "--resume", "{d}", "-q"], "partial"),
    "plot": (["plot", "{d}"], "complete"),
    "animate-gif": (["animate", "{d}", "--format", "gif", "--duration", "1"], "complete"),
    "animate-mp4": (["animate", "{d}", "--format", "mp4", "--duration", "1"], "complete"),
}


def _dir_stamp(folder: Path) -> int | None:
    try:
        return folder.stat().st_mtime_ns
    except FileNotFoundError:
        return None


def _kill_once(
    templates: dict[str, Any],
    command: str,
    delay: float | None,
    where: Path,
    from_first_write: bool = False,
) -> dict[str, Any]:
    """Run ``command`` on a fresh copy of its template, SIGKILL it ``delay`` seconds after its
    start, or after it first writes into the folder (``from_first_write``: a file appears in
    it), or not at all (``delay = None``: it runs to its end); then check every file."""
    args, source = COMMANDS[command]
    where.mkdir(parents=True)
    folder = where / "d"
    if source is not None:
        shutil.copytree(templates[source], folder)
    before = {n: (folder / n).read_bytes() for n in WRITTEN if (folder / n).exists()}
    start = time.monotonic()
    proc = subprocess.Popen(
        [*CLI, *(a.replace("{d}", str(folder)) for a in args)],
        cwd=where,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    first_write = None
    if from_first_write or delay is None:
        stamp = _dir_stamp(folder)
        while proc.poll() is None and _dir_stamp(folder) == stamp:
            time.sleep(0.002)
        first_write = time.monotonic() - start
    if delay is None:
        proc.wait(timeout=600)
    else:
        time.sleep(delay)
    finished = proc.poll() is not None
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    out: dict[str, Any] = {
        "torn": [],
        "took": time.monotonic() - start,
        "first write": first_write,
        "counts": Counter({"files checked": 0, "finished before the kill": int(finished)}),
    }
    counts = out["counts"]
    if finished and proc.returncode != 0:
        out["torn"].append(f"{command}: exited {proc.returncode} on its own: {err[-300:]!r}")
    if not folder.exists():
        return out
    counts["leftover temporary files"] = len(
        [p for p in folder.iterdir() if p.name.startswith(".")]
    )
    for name in WRITTEN:
        path = folder / name
        if not path.exists():
            continue
        counts["files checked"] += 1
        was = "new" if path.read_bytes() != before.get(name) else "previous"
        counts[f"{name} {was}"] += 1
        try:
            check_whole(path)
        except Exception as exc:  # a torn file
            out["torn"].append(f"{command} killed at {delay} s: {name} ({was}): {exc!r}")
    # the folder as a whole: readable, or one clear message (never a traceback)
    try:
        load_result(folder)
    except ErgocoverError:
        counts["folders with one clear error"] += 1
    except Exception as exc:
        out["torn"].append(f"{command} killed at {delay} s: load_result raised {exc!r}")
    return out


def _kill_campaign(
    templates: dict[str, Any], kills: int, seed: int, measure: bool = False
) -> Counter[str]:
    """``kills`` kills spread over the commands. Half land at a uniform random moment of the
    command's life, half at a uniform random moment after its first write into the folder
    (most of a command's life is start-up and building, which write nothing). ``measure``:
    first run each command to its end to time both (and check what it leaves), instead of the
    HORIZON and WRITING of the development machine."""
    rng = random.Random(seed)
    names = [c for c in COMMANDS if c != "animate-mp4" or video_available()]
    base = Path(tempfile.mkdtemp(dir=templates["root"], prefix="kills"))
    totals: Counter[str] = Counter()
    torn: list[str] = []
    horizon = {c: HORIZON[c.replace(" --force", "")] for c in names}
    writing = {c: WRITING[c.replace(" --force", "")] for c in names}
    with ThreadPoolExecutor(max_workers=2) as pool:
        if measure:
            whole = list(
                pool.map(lambda c: _kill_once(templates, c, None, base / f"whole {c}"), names)
            )
            horizon = {c: round(res["took"], 2) for c, res in zip(names, whole)}
            writing = {
                c: round(res["took"] - res["first write"], 2) for c, res in zip(names, whole)
            }
            for res in whole:
                totals["complete runs checked"] += 1
                torn += res["torn"]
        plan = []
        for i in range(kills):
            c, late = names[(i // 2) % len(names)], i % 2 == 1
            plan.append((c, rng.uniform(0.0, 1.1 * (writing if late else horizon)[c]), late))
        results = list(
            pool.map(
                lambda job: _kill_once(
                    templates, job[1][0], job[1][1], base / str(job[0]), job[1][2]
                ),
                enumerate(plan),
            )
        )
    for res in results:
        totals["kills"] += 1
        totals.update(res["counts"])
        torn += res["torn"]
    totals["torn files"] = len(torn)
    print(f"\nkills (seed {seed}; life {horizon}; writing {writing}):")
    print(f"{dict(sorted(totals.items()))}")
    assert not torn, "\n".join(torn)
    return totals


@pytest.mark.long
def test_kills_leave_no_torn_file(templates: dict[str, Any]) -> None:
    totals = _kill_campaign(templates, FAST_KILLS, seed=14)
    assert totals["kills"] == FAST_KILLS and totals["files checked"] > 0


@pytest.mark.slow
def test_kills_leave_no_torn_file_deep(templates: dict[str, Any]) -> None:
    seed = int(os.environ.get("ERGOCOVER_FAULT_SEED", "2017"))
    totals = _kill_campaign(templates, DEEP_KILLS, seed=seed, measure=True)
    assert totals["kills"] >= 200


# --------------------------------------------------------------------------- 2. damaged inputs
KINDS = (
    "result.npz",
    "summary.json",
    "scenario.yaml",
    "checkpoint.npz",
    "scenario file",
    "density.npy",
    "density.png",
)
# kinds whose message may carry a list of "  - field: problem" lines (scenario validation)
LISTS = {"scenario.yaml", "scenario file"}


def _flip(good: bytes, at: int, mask: int) -> bytes:
    b = bytearray(good)
    b[at % len(b)] ^= mask
    return bytes(b)


def _npz_with(good: bytes, key: str | None, action: str, seed: int) -> bytes:
    """``good`` (an .npz) with one array dropped, reshaped, re-typed or replaced."""
    with np.load(io.BytesIO(good)) as d:
        arrays = {k: d[k] for k in d.files}
    key = key if key in arrays else sorted(arrays)[seed % len(arrays)]
    rng = np.random.default_rng(seed)
    v = arrays[key]
    if action == "drop":
        del arrays[key]
    elif action == "reshape":
        arrays[key] = v.reshape(-1)[: max(0, v.size - 1)]
    elif action == "strings":
        arrays[key] = v.astype(str)
    elif action == "complex":
        arrays[key] = v.astype(complex)
    elif action == "scalar":
        arrays[key] = np.asarray(rng.normal())
    else:  # random values, same shape
        arrays[key] = rng.normal(size=v.shape) * 10.0 ** int(rng.integers(-3, 30))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def damaged(kind: str, good: bytes, donors: list[bytes]) -> st.SearchStrategy[tuple[str, bytes]]:
    """Damaged versions of ``good``: truncated, empty, wrong type, bit-flipped, random bytes."""
    others = [d for d in donors if d != good]
    options = [
        st.integers(0, len(good) - 1).map(lambda n: ("truncated", good[:n])),
        st.just(("empty", b"")),
        st.sampled_from(others).map(lambda b: ("wrong type", b)),
        st.tuples(st.integers(0, len(good) - 1), st.integers(1, 255)).map(
            lambda t: ("bit flip", _flip(good, *t))
        ),
        st.binary(max_size=3000).map(lambda b: ("random bytes", b)),
    ]
    if kind.endswith(".npz"):
        with np.load(io.BytesIO(good)) as d:
            keys = sorted(d.files)
        actions = ("drop", "reshape", "strings", "complex", "scalar", "values")
        options.append(
            st.tuples(st.sampled_from(keys), st.sampled_from(actions), st.integers(0, 999)).map(
                lambda t: (f"wrong arrays ({t[1]} {t[0]})", _npz_with(good, *t))
            )
        )
    if kind in LISTS or kind == "summary.json":
        # the right syntax with the wrong content: YAML/JSON values of other types
        values = st.recursive(
            st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=8),
            lambda inner: (
                st.lists(inner, max_size=3)
                | st.dictionaries(st.text(max_size=8), inner, max_size=3)
            ),
            max_leaves=8,
        )
        options.append(values.map(lambda v: ("wrong content", json.dumps(v).encode())))
    return st.one_of(*options)


def _workspace(templates: dict[str, Any], kind: str) -> tuple[Path, Path]:
    """A scratch folder for ``kind`` and the path of the damaged file in it."""
    base = Path(tempfile.mkdtemp(dir=templates["root"], prefix="damage"))
    if kind in ("result.npz", "summary.json", "scenario.yaml"):
        folder = base / "r"
        shutil.copytree(templates["complete"], folder)
        return folder, folder / kind
    if kind == "checkpoint.npz":
        folder = base / "r"
        shutil.copytree(templates["partial"], folder)
        return folder, folder / kind
    if kind == "scenario file":
        return base, base / "scenario-file.yaml"
    name = "map.npy" if kind == "density.npy" else "map.png"
    (base / "scenario-file.yaml").write_text(_density_scenario(name))
    return base, base / name


def load_in_process(
    templates: dict[str, Any], kind: str, folder: Path, path: Path, drawing: bool = False
) -> None:
    """What the commands do with the file of ``kind``; raises ``ErgocoverError`` if damaged.
    ``drawing``: only what `plot` and `animate` read."""
    if kind == "result.npz":
        load_result(folder)
    elif kind == "summary.json":
        load_summary(folder, required=True)
        load_result(folder)
    elif kind == "scenario.yaml":
        domain_lengths(folder)
        if not drawing:
            check_run_memory(prepare(path))  # what `run --resume` reads
    elif kind == "checkpoint.npz":
        state = load_checkpoint(folder, templates["like"])
        Simulation.from_state(templates["problem"], state)
    else:
        check_run_memory(prepare(folder / "scenario-file.yaml"))


COUNTS: Counter[str] = Counter()


def _one_message(kind: str, message: str) -> str | None:
    """What is wrong with ``message`` as the one clear message of a damaged ``kind``."""
    lines = message.rstrip("\n").splitlines()
    if not lines or not lines[0].strip():
        return "empty message"
    if "Traceback" in message:
        return "a traceback"
    extra = [ln for ln in lines[1:] if not (kind in LISTS and ln.startswith("  - "))]
    if extra:
        return f"more than one line: {message!r}"
    return None


def _damage_case(templates: dict[str, Any], kind: str, case: tuple[str, bytes]) -> None:
    how, data = case
    folder, path = _workspace(templates, kind)
    try:
        path.write_bytes(data)
        COUNTS[f"{kind}: {how}"] += 1
        COUNTS["damaged files (in-process)"] += 1
        try:
            load_in_process(templates, kind, folder, path)
        except ErgocoverError as err:
            problem = _one_message(kind, str(err))
            assert problem is None, f"{kind} ({how}): {problem}"
            COUNTS["clear messages"] += 1
        except Exception as err:
            COUNTS["tracebacks"] += 1
            raise AssertionError(f"{kind} ({how}): {type(err).__name__}: {err}") from err
        else:
            COUNTS["still readable"] += 1
    finally:
        shutil.rmtree(folder, ignore_errors=True)


SETTINGS: dict[str, Any] = {
    "deadline": None,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
    "database": None,
}


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=FAST_PER_KIND, **SETTINGS)
@given(data=st.data())
def test_damaged_files_give_one_message(
    templates: dict[str, Any], kind: str, data: st.DataObject
) -> None:
    good = templates["good"][kind]
    _damage_case(templates, kind, data.draw(damaged(kind, good, templates["donors"])))


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=DEEP_PER_KIND, **SETTINGS)
@given(data=st.data())
def test_damaged_files_give_one_message_deep(
    templates: dict[str, Any], kind: str, data: st.DataObject
) -> None:
    good = templates["good"][kind]
    _damage_case(templates, kind, data.draw(damaged(kind, good, templates["donors"])))


# which command reads each kind of file, as the user would call it
def _cli_args(kind: str, folder: Path, path: Path, i: int) -> list[str]:
    if kind == "result.npz":
        return (
            ["plot", str(folder)] if i % 2 == 0 else ["animate", str(folder), "--duration", "0.2"]
        )
    if kind == "summary.json":
        return ["summary", str(folder)] if i % 2 == 0 else ["plot", str(folder)]
    if kind == "scenario.yaml":
        return (
            ["plot", str(folder)] if i % 2 == 0 else ["animate", str(folder), "--duration", "0.2"]
        )
    if kind == "checkpoint.npz":
        return ["run", "--resume", str(folder), "-q", "--no-plots"]
    scen = str(folder / "scenario-file.yaml")
    return ["validate", scen] if i % 2 == 0 else ["run", scen, "--out", "o", "-q", "--no-plots"]


def _cli_sample(templates: dict[str, Any], per_kind: int, seed: int) -> Counter[str]:
    rng = random.Random(seed)
    jobs: list[tuple[str, int, tuple[str, bytes]]] = []
    for kind in KINDS:
        good = templates["good"][kind]
        for i in range(per_kind):
            how = rng.choice(["truncated", "empty", "wrong type", "random bytes", "bit flip"])
            if how == "truncated":
                data = good[: rng.randrange(len(good))]
            elif how == "empty":
                data = b""
            elif how == "wrong type":
                data = rng.choice([d for d in templates["donors"] if d != good])
            elif how == "bit flip":
                data = _flip(good, rng.randrange(len(good)), rng.randrange(1, 256))
            else:
                data = rng.randbytes(rng.randrange(1, 3000))
            jobs.append((kind, i, (how, data)))

    def one(job: tuple[str, int, tuple[str, bytes]]) -> tuple[str, str | None]:
        kind, i, (how, data) = job
        folder, path = _workspace(templates, kind)
        path.write_bytes(data)
        args = _cli_args(kind, folder, path, i)
        try:  # what this command reads, in-process: the exit code to expect
            if args[0] == "summary":
                load_summary(folder, required=True)
            else:
                load_in_process(templates, kind, folder, path, drawing=True)
            expect = 0
        except ErgocoverError:
            expect = 2
        r = cli(*args, cwd=folder)
        label = f"{kind} ({how}) via `{args[0]}`"
        if "Traceback" in r.stderr:
            return "tracebacks", f"{label}: {r.stderr[-800:]}"
        if r.returncode != expect:
            return (
                "wrong exit codes",
                f"{label}: exit {r.returncode}, expected {expect}: {r.stderr}",
            )
        if expect == 2:
            if not r.stderr.startswith("error: "):
                return "unclear messages", f"{label}: {r.stderr!r}"
            problem = _one_message(kind, r.stderr)
            if problem is not None:
                return "unclear messages", f"{label}: {problem}"
        return "clear messages" if expect == 2 else "still readable", None

    with ThreadPoolExecutor(max_workers=2) as pool:
        outcomes = list(pool.map(one, jobs))
    totals: Counter[str] = Counter({"damaged files (CLI)": len(jobs)})
    totals.update(k for k, _ in outcomes)
    print(f"\nCLI sample (seed {seed}): {dict(totals)}")
    bad = [msg for _, msg in outcomes if msg is not None]
    assert not bad, "\n\n".join(bad)
    return totals


def test_damaged_files_through_the_cli(templates: dict[str, Any]) -> None:
    totals = _cli_sample(templates, FAST_CLI_PER_KIND, seed=14)
    assert totals["damaged files (CLI)"] == len(KINDS) * FAST_CLI_PER_KIND


@pytest.mark.slow
def test_damaged_files_through_the_cli_deep(templates: dict[str, Any]) -> None:
    totals = _cli_sample(templates, DEEP_CLI_PER_KIND, seed=2017)
    assert totals["damaged files (CLI)"] >= 70


def test_print_damage_counts() -> None:
    """Runs last in this module: the in-process counts of the damage tests above."""
    print(f"\ndamaged files in-process: {dict(sorted(COUNTS.items()))}")
