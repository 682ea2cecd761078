"""Long run of the stateful firmware fuzzer (embedded/tests/fuzz_session.c, under ASan + UBSan) and the gcov
line coverage of the firmware core; writes benchmarks/results/fuzz_firmware.json (quoted in docs/hardware.md).

    nice -n 10 python benchmarks/fuzz_firmware.py [--ticks 10000000] [--seeds 4]

The ticks are split evenly over the seeds (one process after the other, so one core is used). Each run checks
its invariants at every tick and exits non-zero at the first broken one; this script then stops with exit 1.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from brach_drake.provenance import with_provenance

ROOT = Path(__file__).resolve().parents[1]
EMB = ROOT / "embedded"
OUT = ROOT / "benchmarks" / "results" / "fuzz_firmware.json"
RUN = re.compile(
    r"fuzz_session: seed (\d+), (\d+) ticks: IDLE (\d+) HOMING (\d+) READY (\d+) SWING (\d+) HOLD (\d+) "
    r"FAULT (\d+); (\d+) swings completed \((\d+) TVLQR, (\d+) of them patched\), (\d+) fault entries, "
    r"(\d+) glitches, (\d+) link drops; step CPU "
    r"time mean ([0-9.]+) us, max ([0-9.]+) us, (\d+) ticks above ([0-9.]+) us"
)
MODES = ("IDLE", "HOMING", "READY", "SWING", "HOLD", "FAULT")


def _make(*args: str) -> str:
    cmd = ["make", "-C", str(EMB), "--no-print-directory", *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"make {' '.join(args)} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r.stdout


def _positive(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ticks", type=_positive, default=10_000_000, help="ticks in all (default 1e7)")
    ap.add_argument("--seeds", type=_positive, default=4, help="number of seeds (default 4)")
    args = ap.parse_args()
    _make("build/host/fuzz_session")
    exe = EMB / "build" / "host" / "fuzz_session"
    per_seed = -(-args.ticks // args.seeds)
    runs, wall0 = [], time.perf_counter()
    for seed in range(1, args.seeds + 1):
        t0 = time.perf_counter()
        r = subprocess.run([str(exe), str(seed), str(per_seed)], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            sys.exit(f"seed {seed}: invariant broken (exit {r.returncode}):\n{r.stderr[-3000:]}")
        m = RUN.search(r.stdout)
        if m is None:
            sys.exit(f"seed {seed}: unexpected output:\n{r.stdout[-2000:]}")
        g = m.groups()
        runs.append(
            {
                "seed": int(g[0]),
                "ticks": int(g[1]),
                "mode_ticks": dict(zip(MODES, map(int, g[2:8]), strict=True)),
                "swings_completed": int(g[8]),
                "tvlqr_swings": int(g[9]),
                "patched_swings": int(g[10]),
                "fault_entries": int(g[11]),
                "glitches": int(g[12]),
                "link_drops": int(g[13]),
                "step_cpu_mean_us": float(g[14]),
                "step_cpu_max_us": float(g[15]),
                "ticks_above_slow_threshold": int(g[16]),
                "slow_threshold_us": float(g[17]),
                "wall_s": round(wall, 1),
            }
        )
        print(f"seed {seed}: {per_seed} ticks ok in {wall:.0f} s", flush=True)
    coverage = {}
    for unit in ("1", "0"):
        text = _make("coverage", f"COVERAGE_UNIT_TESTS={unit}")
        key = "unit_tests_and_fuzzer" if unit == "1" else "fuzzer_alone"
        coverage[key] = {
            Path(f).name: float(p)
            for f, p in re.findall(r"^(\S+/firmware/\w+\.c) ([0-9.]+)% of \d+", text, re.M)
        }
    total = sum(r["ticks"] for r in runs)
    result = {
        "what": "stateful firmware fuzzer (embedded/tests/fuzz_session.c) under ASan + UBSan",
        "ticks": total,
        "invariants_broken": 0,
        "mode_ticks": {k: sum(r["mode_ticks"][k] for r in runs) for k in MODES},
        "swings_completed": sum(r["swings_completed"] for r in runs),
        "tvlqr_swings": sum(r["tvlqr_swings"] for r in runs),
        "patched_swings": sum(r["patched_swings"] for r in runs),
        "fault_entries": sum(r["fault_entries"] for r in runs),
        "glitches": sum(r["glitches"] for r in runs),
        "link_drops": sum(r["link_drops"] for r in runs),
        "step_cpu_max_us": max(r["step_cpu_max_us"] for r in runs),
        "step_cpu_mean_us": round(sum(r["step_cpu_mean_us"] * r["ticks"] for r in runs) / total, 3),
        "ticks_above_slow_threshold": sum(r["ticks_above_slow_threshold"] for r in runs),
        "wall_s": round(time.perf_counter() - wall0, 1),
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "line_coverage_percent": coverage,
        "runs": runs,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(with_provenance(result), indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}, indent=1))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
