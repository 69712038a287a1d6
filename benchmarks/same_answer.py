"""Same inputs, same answer: one flightval command run idle and again beside CPU-bound processes.

    python benchmarks/same_answer.py [--burners 2] [--] [optimize arguments ...]

Runs ``python -m flightval optimize --json --no-validate`` (with the arguments given; by default
the reference scenario, its shipped work limit, ``--formulation all``) once on the machine as it
is and once with ``--burners`` busy loops beside it (both cores of a 2-core machine taken), then
prints, per formulation, Ψ(tf), the work spent, what stopped the search and the wall time of each
run, and whether every number that should be the same is the same to the last digit. Exit status
1 when they differ.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import subprocess
import sys
import tempfile
import time

#: What must be equal between the two runs (per formulation); times are shown, never compared.
SAME = ("psi_tf_deg", "psi_tf_simulated_deg", "status", "gap", "dual_bound_deg", "limit_hit", "work")


def burn(stop_at: float) -> None:
    """Keep one processor busy until the clock reads ``stop_at``."""
    while time.time() < stop_at:
        pass


def run(arguments: list[str], burners: int) -> tuple[dict, float]:
    """The optimize JSON and the wall time of one run, with ``burners`` busy processes beside it."""
    workers = [multiprocessing.Process(target=burn, args=(time.time() + 7200,), daemon=True) for _ in range(burners)]
    for worker in workers:
        worker.start()
    try:
        with tempfile.TemporaryDirectory(prefix="flightval-same-answer-") as out:
            started = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "flightval", "optimize", "--json", "--no-validate", "--quiet",
                                   "--out", out, *arguments], capture_output=True, text=True)
            wall_s = time.perf_counter() - started
    finally:
        for worker in workers:
            worker.terminate()
    if done.returncode != 0:
        sys.exit(f"same_answer: optimize failed ({done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout), wall_s


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burners", type=int, default=2, help="busy processes beside the second run (default 2)")
    parser.add_argument("optimize", nargs=argparse.REMAINDER, help="arguments of optimize (after --)")
    args = parser.parse_args()
    arguments = [a for a in args.optimize if a != "--"] or ["--formulation", "all"]
    idle, idle_s = run(arguments, 0)
    loaded, loaded_s = run(arguments, args.burners)
    print(f"optimize {' '.join(arguments)}: idle {idle_s:.1f} s, beside {args.burners} busy processes "
          f"{loaded_s:.1f} s")
    names = [name for name in idle if isinstance(idle[name], dict)]
    print(f"  {'formulation':<13s}{'psi(tf) idle':>22s}{'psi(tf) loaded':>22s}{'work':>9s}  {'limit':<6s} same")
    all_same = True
    for name in names:
        a, b = idle[name], loaded[name]
        same = all(a.get(key) == b.get(key) for key in SAME)
        all_same &= same
        print(f"  {name:<13s}{a['psi_tf_deg']!r:>22}{b['psi_tf_deg']!r:>22}{a['work']:>9d}  {str(a['limit_hit']):<6s} "
              f"{'yes' if same else 'NO: ' + ', '.join(k for k in SAME if a.get(k) != b.get(k))}")
    return 0 if all_same else 1


if __name__ == "__main__":
    sys.exit(main())
