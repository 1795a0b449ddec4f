"""Steps per second of a session on the load model's scheduler, beside the bare learner.

Both drive the same learner through the step API on Woods2 (N = 800) for the same number of
problems. ``bare`` is a plain loop (sense, decide, act, world step, reward). ``scheduled`` is a
SimPy session with a simulated human teacher in anytime teaching who stays available the whole
run and has budget enough never to run out, so every step is a robot process step on the
clock (a timeout, the teacher judging the move, and now and then an intervention), recorded
through the recorder. Target: scheduled >= 1/3 of bare.

Usage: python benchmarks/bench_scheduler.py [--problems 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from study.ics import XCS, XCSConfig
from study.load_model import ClockConfig
from study.protocol import Condition
from study.session import build_session, play_problem, problem_mode
from study.teachers import HumanFactors
from study.teaching import TeacherConfig, TeacherKind, TeachingConfig, Timing
from study.world import Woods, load_map


def bare(problems: int, seed: int) -> tuple[int, float]:
    grid = load_map("woods2")
    world = Woods(grid, rng=np.random.default_rng(seed))
    learner = XCS(XCSConfig(), seed=seed)
    steps = 0
    begin = time.perf_counter()
    for problem in range(problems):
        steps += play_problem(world, learner, problem_mode(problem), world.draw_start()).steps
    return steps, time.perf_counter() - begin


def scheduled(problems: int, seed: int, judging: bool = True) -> tuple[int, float, int]:
    """``judging=False``: a scripted teacher that judges no move (the scheduler's own cost)."""
    teacher = (TeacherConfig(kind=TeacherKind.HUMAN,
                             human=HumanFactors(watch_mean_s=60.0, away_mean_s=20.0))
               if judging else TeacherConfig(kind=TeacherKind.SCRIPTED, moves=(0,)))
    teaching = TeachingConfig(timing=Timing.ANYTIME, budget=10**9, teacher=teacher)
    condition = Condition(name="bench", teaching=teaching,
                          clock=ClockConfig(available_s=1e12))
    built = build_session(condition, 0, run_seed=seed, problems=problems)
    begin = time.perf_counter()
    built.scheduler.run()
    seconds = time.perf_counter() - begin
    rows = built.rows.frame("bench", 0)
    return int(rows["steps"].sum()), seconds, int(rows["interventions"].sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    bare(20, args.seed)  # load the compile cache outside the timing
    scheduled(20, args.seed)
    scheduled(20, args.seed, judging=False)
    # The three are measured in turn, round after round, so that a slower spell of a shared
    # machine lowers all of them alike instead of one: the ratios are those of each round.
    rounds = []
    for _ in range(args.repeats):
        steps, seconds = bare(args.problems, args.seed)
        judged = scheduled(args.problems, args.seed)
        quiet = scheduled(args.problems, args.seed, judging=False)
        rounds.append((steps / seconds, judged[0] / judged[1], quiet[0] / quiet[1], judged[2]))
    bare_rate, judged_rate, quiet_rate, interventions = (np.array(column)
                                                         for column in zip(*rounds))
    ratio, quiet_ratio = judged_rate / bare_rate, quiet_rate / bare_rate
    print(f"Woods2, N = 800, {args.problems} problems, {args.repeats} rounds (best):")
    print(f"  bare step API loop                                   {bare_rate.max():10,.0f} steps/s")
    print(f"  scheduled, simulated human in anytime teaching       {judged_rate.max():10,.0f} "
          f"steps/s  ({interventions[0]} interventions)")
    print(f"  scheduled, a teacher who never steps in              {quiet_rate.max():10,.0f} steps/s")
    print(f"  scheduled (simulated human) / bare, per round: median {np.median(ratio):.2f}, "
          f"range {ratio.min():.2f}-{ratio.max():.2f}   (target: >= 0.33)")
    print(f"  without interventions: median {np.median(quiet_ratio):.2f}, "
          f"range {quiet_ratio.min():.2f}-{quiet_ratio.max():.2f}")


if __name__ == "__main__":
    main()
