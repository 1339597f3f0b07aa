"""``python -m benchmarks``: run the cases, print the table, write ``benchmarks/results.json``."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.cases import CASES, case7
from benchmarks.readme import update_readme

HERE = Path(__file__).resolve().parent


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _met(entry: dict[str, Any]) -> str:
    target = entry.get("target")
    if target is None or "median" not in entry:
        return ""
    return "yes" if entry["median"] <= target else "NO"


def table(rows: list[dict[str, Any]], before: dict[str, dict[str, Any]] | None) -> str:
    head = ["case", "name", "unit", "median", "IQR", "min..max", "ref median", "speed-up"]
    head += ["target", "met"]
    if before:
        head.insert(4, "before")
    lines = []
    for e in rows:
        if "skipped" in e or "error" in e:
            lines.append(
                [e["case"], e["name"], "", "skipped: " + e.get("skipped", e.get("error", ""))[:60]]
            )
            continue
        iqr = f"{_fmt(e.get('q1'))}..{_fmt(e.get('q3'))}" if "q1" in e else ""
        rng = f"{_fmt(e.get('min'))}..{_fmt(e.get('max'))}" if "min" in e else ""
        row = [
            e["case"],
            e["name"],
            e.get("unit", ""),
            _fmt(e.get("median")),
            iqr,
            rng,
            _fmt(e.get("reference_median")),
            f"{e['speedup']:.1f}x" if "speedup" in e else "",
            _fmt(e.get("target")),
            _met(e),
        ]
        if before:
            old = before.get(e["name"], {})
            row.insert(4, _fmt(old.get("median")))
        lines.append(row)
    widths = [
        max(len(str(r[i])) if i < len(r) else 0 for r in [head, *lines]) for i in range(len(head))
    ]
    out = ["  ".join(str(h).ljust(w) for h, w in zip(head, widths))]
    out.append("  ".join("-" * w for w in widths))
    for r in lines:
        out.append("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repeats and steps")
    ap.add_argument(
        "--case", action="append", choices=[*CASES, "7"], help="run only these cases (repeatable)"
    )
    ap.add_argument(
        "--long-steps",
        "--rss-steps",
        type=int,
        default=None,
        help="steps that case 7 runs of its 2e7 (default 200,000; 20,000 with --quick)",
    )
    ap.add_argument(
        "--long", action="store_true", help="case 7 runs all 2e7 steps (about 10 minutes)"
    )
    ap.add_argument(
        "--readme",
        action="store_true",
        help="only regenerate the performance table of README.md from --out (runs nothing)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="results file (default benchmarks/results.json for a full run; a run of some "
        "cases, or --quick, writes benchmarks/results-partial.json, so that it never replaces "
        "the full results the README's table is made from)",
    )
    ap.add_argument(
        "--compare", type=Path, default=None, help="an earlier results.json shown as 'before'"
    )
    ap.add_argument(
        "--blas-threads",
        type=int,
        default=None,
        help="run with OPENBLAS_NUM_THREADS (and OMP_NUM_THREADS) set to this (re-executes); "
        "on a shared 2-core machine multi-threaded BLAS makes the mid-size products erratic",
    )
    args = ap.parse_args(argv)
    full = not args.case and not args.quick
    if args.out is None:
        args.out = HERE / ("results.json" if full or args.readme else "results-partial.json")
    if args.readme:
        readme = HERE.parent / "README.md"
        results = json.loads(args.out.read_text())
        meta = results.get("meta", {})
        if meta.get("quick") or len(meta.get("cases_run", [])) < len(CASES) + 1:
            print(
                f"{args.out} holds a partial or --quick run (cases {meta.get('cases_run')}); "
                "the README's table is made from a full run: python -m benchmarks",
                file=sys.stderr,
            )
            return 2
        changed = update_readme(readme, results)
        print(f"{readme}: {'table regenerated' if changed else 'table already up to date'}")
        return 0
    if args.blas_threads is not None and os.environ.get("OPENBLAS_NUM_THREADS") != str(
        args.blas_threads
    ):
        env = dict(os.environ)
        env["OPENBLAS_NUM_THREADS"] = env["OMP_NUM_THREADS"] = str(args.blas_threads)
        argv_full = sys.argv[1:] if argv is None else argv
        os.execve(sys.executable, [sys.executable, "-m", "benchmarks", *argv_full], env)
    # case 7 first: its subprocess then forks from a small parent (see cases.case7)
    chosen = args.case or ["7", *CASES]
    rows: list[dict[str, Any]] = []
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    for key in chosen:
        print(f"case {key} ...", file=sys.stderr, flush=True)
        if key == "7":
            rows.extend(case7(args.quick, args.long_steps, args.long))
        else:
            rows.extend(CASES[key](args.quick))
    before = None
    if args.compare is not None:
        old = json.loads(args.compare.read_text())
        before = {e["name"]: e for e in old.get("cases", [])}
        for e in rows:
            if e["name"] in before and "median" in before[e["name"]]:
                e["before_median"] = before[e["name"]]["median"]
    try:
        import numba

        numba_version: str | None = numba.__version__
    except ImportError:
        numba_version = None
    import ergocover

    meta = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "numba": numba_version,
        "ergocover": getattr(ergocover, "__version__", "?"),
        "ergocover_path": str(Path(ergocover.__file__).parent),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_start": load_start,
        "load_average": os.getloadavg(),
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "quick": args.quick,
        "cases_run": chosen,
        "total_s": time.perf_counter() - t0,
    }
    print(table(rows, before))
    args.out.write_text(json.dumps({"meta": meta, "cases": rows}, indent=2) + "\n")
    print(f"\nwrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
