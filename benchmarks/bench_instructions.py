"""Instructions per step of the scheduler benchmark's sessions, counted by callgrind.

``bench_scheduler.py`` times the bare loop and the scheduled session on the wall clock, which
this shared machine blurs by a third within a minute. Instruction counts do not drift: this
script runs each session once under valgrind's callgrind, counting only the session itself
(instrumentation is switched on after the imports, the compile-cache load and a warm-up
session, and off after it), and prints instructions per step and their ratio. A change to the
scheduler's hot path shows here to the tenth of a percent; what it does to the time still has
to be read off ``bench_scheduler.py`` (instructions are not cycles: the interpreter's code and
the compiled kernels run at different rates).

``--only clock`` counts the scheduled session's clock alone, as ``bench_scheduler.py`` prints
its part on the clock beside the whole.

Needs valgrind (``apt install valgrind``); takes some two minutes per session.

Usage: python benchmarks/bench_instructions.py [--problems 2000] [--only SESSION ...]
"""

from __future__ import annotations

import argparse
import gc
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

#: the sessions of bench_scheduler.py: its bare loop, taught inline loop, scheduled session with
#: the simulated person, and scheduled session with a teacher who never steps in; ``clock``: the
#: scheduled session with the person counted on its clock alone (its recording not closed)
SESSIONS = ("bare", "inline", "scheduled", "quiet", "clock")


def _count(session: str, problems: int, seed: int) -> None:
    """Inside valgrind: warm up, then run one session with instrumentation on."""
    sys.path.insert(0, str(Path(__file__).parent))
    import bench_scheduler as bench

    run = {"bare": bench.bare, "inline": bench.taught_inline, "scheduled": bench.scheduled,
           "quiet": lambda problems, seed: bench.scheduled(problems, seed, judging=False),
           "clock": bench.scheduled}[session]
    run(20, seed)
    run(200, seed)
    control = ["callgrind_control", "--instr"]

    def counted(work):
        subprocess.run([*control, "on", str(os.getpid())], check=True, capture_output=True)
        result = work()
        subprocess.run([*control, "off", str(os.getpid())], check=True, capture_output=True)
        return result

    if session == "clock":
        built = bench.build_scheduled(problems, seed)
        gc.collect()  # (as below)
        counted(built.run_clock)
        print(f"steps {built.recorder.step}")
        return
    # The imports leave a full collection due (see bench_scheduler.py): collected here, so that
    # it falls outside the count instead of in whichever session allocates first.
    gc.collect()
    result = counted(lambda: run(problems, seed))
    print(f"steps {result[0]}")


def _measure(session: str, problems: int, seed: int) -> tuple[int, int]:
    """(steps, instructions) of one session, from a valgrind run of this script."""
    with tempfile.TemporaryDirectory() as folder:
        done = subprocess.run(
            ["valgrind", "--tool=callgrind", "--instr-atstart=no",
             f"--callgrind-out-file={Path(folder) / 'callgrind.out'}", sys.executable, __file__,
             "--inside", session, "--problems", str(problems), "--seed", str(seed)],
            capture_output=True, text=True)
    steps = re.search(r"^steps (\d+)$", done.stdout, re.MULTILINE)
    collected = re.search(r"Collected : (\d+)", done.stderr)
    if done.returncode != 0 or steps is None or collected is None:
        sys.exit(f"bench_instructions: the {session} session under valgrind failed "
                 f"(exit {done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
    return int(steps.group(1)), int(collected.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--only", choices=SESSIONS, nargs="+",
                        help="these sessions (default: bare and scheduled)")
    parser.add_argument("--inside", choices=SESSIONS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.inside:
        _count(args.inside, args.problems, args.seed)
        return
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        sys.exit("bench_instructions: needs valgrind and callgrind_control on PATH "
                 "(apt install valgrind)")
    per_step = {}
    for session in args.only or ("bare", "scheduled"):
        steps, instructions = _measure(session, args.problems, args.seed)
        per_step[session] = instructions / steps
        print(f"  {session:9s} {steps:7,d} steps {instructions / 1e9:7.3f} G instructions "
              f"{per_step[session] / 1e3:7.1f} k per step", flush=True)
    for session in ("inline", "scheduled", "quiet", "clock"):
        if "bare" in per_step and session in per_step:
            print(f"  {session} / bare, steps per instruction: "
                  f"{per_step['bare'] / per_step[session]:.3f}")


if __name__ == "__main__":
    main()
