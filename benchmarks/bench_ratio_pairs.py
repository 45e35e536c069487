"""The continuous filter's step against the hybrid's, this code and another commit's, in alternating processes.

The target "the continuous filter at most 2 times the hybrid's cost a particle-step" is a ratio taken within
one run, so each run of ``bench_filters_speed.py --filters continuous hybrid`` reports its own (both filters
in the same minutes, alternating). This checks the other commit out in a temporary worktree and runs that
benchmark in fresh processes of each code in turn, the order swapped every pair, so that each code's ratios
meet the same spells; it reports, per particle count, each code's median steps and ratio (the medians
and the range over its runs) and the pairs' median difference of the continuous step. A change that is not
one for speed alone (its estimates differ in the last bits) cannot be paired step by step as
``bench_step_pairs.py`` pairs them; this pairs whole runs.

    python benchmarks/bench_ratio_pairs.py --before HEAD~1
    python benchmarks/bench_ratio_pairs.py --before 74c956f --pairs 4 --particles 400 1000 10000

Writes ``benchmarks/results/ratio_pairs.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def run(tree: Path, particles: list[int], steps: int, out: Path) -> dict:
    """One run of bench_filters_speed.py in ``tree`` (its own code): {M: (continuous us, hybrid us)}."""
    r = subprocess.run([sys.executable, str(tree / "benchmarks" / "bench_filters_speed.py"), "--filters",
                        "continuous", "hybrid", "--particles", *map(str, particles), "--steps", str(steps),
                        "--out", str(out)], cwd=tree, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"bench_filters_speed.py in {tree} failed:\n{r.stderr}")
    steps_us: dict = {}
    for row in json.loads(out.read_text())["results"]:
        steps_us.setdefault(row["particles"], {})[row["filter"]] = row["median_step_us"]
    return {m: (v["continuous"], v["hybrid"]) for m, v in steps_us.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", required=True, help="the commit to compare with (any git revision)")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--particles", nargs="+", type=int, default=[400, 1000, 10000])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--out", default=str(HERE / "results" / "ratio_pairs.json"))
    a = ap.parse_args(argv)
    if a.pairs < 1 or a.steps < 1 or min(a.particles) < 1:
        ap.error("--pairs, --steps and --particles must be at least 1")
    sys.path.insert(0, str(HERE))
    import record

    before_sha = record.commit_of(ROOT, a.before)
    if before_sha is None:
        ap.error(f"--before: {a.before!r} is not a commit of this repository")
    runs: dict = {"before": [], "now": []}
    with tempfile.TemporaryDirectory() as tmp, record.worktree(ROOT, before_sha, tmp) as tree:
        codes = {"before": tree, "now": ROOT}
        for i in range(a.pairs):
            for name in (("before", "now") if i % 2 == 0 else ("now", "before")):
                runs[name].append(run(codes[name], a.particles, a.steps, Path(tmp) / f"{name}.json"))
            print(f"pair {i + 1}: " + "  ".join(
                f"M={m} {runs['before'][-1][m][0] / runs['before'][-1][m][1]:.2f} -> "
                f"{runs['now'][-1][m][0] / runs['now'][-1][m][1]:.2f}" for m in a.particles), flush=True)
    summary = {}
    for m in a.particles:
        s = {}
        for name in ("before", "now"):
            ratios = [r[m][0] / r[m][1] for r in runs[name]]
            s[name] = {"continuous_us": statistics.median(r[m][0] for r in runs[name]),
                       "hybrid_us": statistics.median(r[m][1] for r in runs[name]),
                       "ratio": statistics.median(ratios), "ratio_range": [min(ratios), max(ratios)]}
        diffs = [n[m][0] - b[m][0] for b, n in zip(runs["before"], runs["now"])]
        s["continuous_pairs_median_difference_us"] = statistics.median(diffs)
        s["continuous_pairs_faster"] = sum(d < 0 for d in diffs)
        summary[m] = s
        print(f"M={m:6d}  continuous {s['before']['continuous_us']:8.1f} -> {s['now']['continuous_us']:8.1f} us "
              f"({s['continuous_pairs_median_difference_us']:+.1f}, {s['continuous_pairs_faster']} of {a.pairs} "
              f"faster)  hybrid {s['before']['hybrid_us']:7.1f} -> {s['now']['hybrid_us']:7.1f} us  ratio "
              f"{s['before']['ratio']:.2f} ({s['before']['ratio_range'][0]:.2f}-{s['before']['ratio_range'][1]:.2f})"
              f" -> {s['now']['ratio']:.2f} ({s['now']['ratio_range'][0]:.2f}-{s['now']['ratio_range'][1]:.2f})")
    doc = {"command": "python benchmarks/bench_ratio_pairs.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "machine": record.machine(), "before": before_sha, "steps": a.steps,
           "runs": {k: [{str(m): list(v) for m, v in r.items()} for r in rs] for k, rs in runs.items()},
           "summary": {str(m): s for m, s in summary.items()}}
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
