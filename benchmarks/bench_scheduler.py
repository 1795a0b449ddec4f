"""Steps per second of a session on the load model's scheduler, beside the bare learner.

All drive the same learner through the step API on Woods2 (N = 800) for the same number of
problems. ``bare`` is a plain loop (sense, decide, act, world step, reward). ``scheduled`` is a
SimPy session with a simulated human teacher in anytime teaching who stays available the whole
run and has budget enough never to run out, so every step is a robot process step on the
clock (a wait on the batch clock - passed at once when nothing is due meanwhile - the teacher
judging the move, and now and then an intervention), recorded through the recorder. It is timed
whole, as a sweep runs it (``BuiltSession.run``: the clock, then the recording closed - its event
table made from the rows kept in memory - and the session's tables and load); the part on the
clock alone is printed beside it, as the figures before 2026-12-20 were (they left the closing
out). Target: scheduled >= 1/3 of bare.

``taught inline`` is a second reference: the same learner taught by the same simulated person,
in a plain loop without the scheduler - a wrong move the person notices (judged, lapses and
vigilance as in the session, attention dwell times counted in steps of ``step_s``) is taken over
on the next step, the step most reactions land in on the clock. It does the kinds of learner
work the scheduled session does (decide before covering, rule generation, problems shortened by
the teaching), though not exactly as much: the session takes about one intervention in eight a
step later (reaction times above a step) and voids a few at resets, so this loop has some 8%
fewer steps and 5% more taught ones (a loop that models those came out a few percent faster,
near the noise). The ratio against it is roughly what the scheduler, the teacher's timeline
and the recorder cost; the ratio against ``bare``, which the target is set against, adds what
teaching costs the learner and the shorter problems.

Usage: python benchmarks/bench_scheduler.py [--problems 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np

from study.ics import XCS, XCSConfig
from study.load_model import ClockConfig
from study.protocol import Condition
from study.session import BuiltSession, build_session, play_problem, problem_mode
from study.teachers import Cue, HumanFactors, Situation
from study.teaching import TeacherConfig, TeacherKind, TeachingConfig, Timing, make_teacher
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


PERSON = TeacherConfig(kind=TeacherKind.HUMAN,
                       human=HumanFactors(watch_mean_s=60.0, away_mean_s=20.0))


def taught_inline(problems: int, seed: int) -> tuple[int, float, int]:
    """The same learner and person without the scheduler (see the module docstring)."""
    world = Woods(load_map("woods2"), rng=np.random.default_rng(seed))
    learner = XCS(XCSConfig(), seed=seed)
    teacher = make_teacher(PERSON, world.tables, np.random.default_rng(seed + 1),
                           np.random.default_rng(seed + 2))
    step_s = ClockConfig().step_s
    steps = interventions = 0
    watching, attention_ends = True, teacher.attention_dwell(True)
    begin = time.perf_counter()
    for problem in range(problems):
        learner.begin_problem(problem_mode(problem))
        teacher.reset()
        world.reset(world.draw_start())
        take_over = False
        while True:
            cell = world.cell
            learner.sense(world.observation, cover=False)
            action = learner.decide()
            instruction = None
            if take_over:
                situation = Situation(cell=cell, observation=world.observation, decision=action,
                                      problem=problem, step=world.steps, time_s=steps * step_s)
                instruction = teacher.instruct(situation)
            if instruction is None:  # the learner's own move (also after a declined take-over)
                learner.cover()
            else:
                learner.teach(instruction)
                action = instruction
                interventions += 1
            learner.act(action)
            _, reward, terminated, truncated = world.step(action)
            learner.reward(reward, terminated)
            steps += 1
            while steps * step_s >= attention_ends:
                watching = not watching
                attention_ends += teacher.attention_dwell(watching)
            # the person judges the learner's own moves only, as in the session
            take_over = (instruction is None and not (terminated or truncated) and watching
                         and teacher.judges_wrong(cell, action)
                         and teacher.notices(Cue.MOVE, steps * step_s))
            if terminated or truncated:
                break
        learner.end_problem()
    return steps, time.perf_counter() - begin, interventions


def build_scheduled(problems: int, seed: int, judging: bool = True) -> BuiltSession:
    """The scheduled session, ready to run; ``judging=False``: a scripted teacher that judges
    no move (the scheduler's own cost)."""
    teacher = PERSON if judging else TeacherConfig(kind=TeacherKind.SCRIPTED, moves=(0,))
    teaching = TeachingConfig(timing=Timing.ANYTIME, budget=10**9, teacher=teacher)
    condition = Condition(name="bench", teaching=teaching,
                          clock=ClockConfig(available_s=1e12))
    return build_session(condition, 0, run_seed=seed, problems=problems)


def scheduled(problems: int, seed: int, judging: bool = True) -> tuple[int, float, int, float]:
    """(steps, seconds, interventions, seconds on the clock alone) of a whole session, as
    ``BuiltSession.run`` runs it (see :func:`build_scheduled`)."""
    built = build_scheduled(problems, seed, judging)
    begin = time.perf_counter()
    built.run_clock()  # (BuiltSession.run, in its two halves)
    clock_end = time.perf_counter()
    rows = built.close().problems  # the event table's columns are made here
    end = time.perf_counter()
    return (int(rows["steps"].sum()), end - begin, int(rows["interventions"].sum()),
            clock_end - begin)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    bare(20, args.seed)  # load the compile cache outside the timing
    taught_inline(20, args.seed)
    scheduled(20, args.seed)
    scheduled(20, args.seed, judging=False)
    # The imports (numba, pandas, the compile cache) leave some 150,000 objects that no full
    # garbage collection has seen yet, so the first session to allocate enough sets one off:
    # about 50 ms, a quarter of a scheduled session, once per process. It is collected here, as
    # the compile cache is loaded above: a cost of starting a process, not of a session's
    # steps (the collections that the sessions' own allocations set off stay in the timing).
    gc.collect()
    # The four are measured in turn, round after round, so that a slower spell of a shared
    # machine lowers all of them alike instead of one: the ratios are those of each round.
    rounds = []
    for _ in range(args.repeats):
        steps, seconds = bare(args.problems, args.seed)
        inline = taught_inline(args.problems, args.seed)
        judged = scheduled(args.problems, args.seed)
        quiet = scheduled(args.problems, args.seed, judging=False)
        rounds.append((steps / seconds, inline[0] / inline[1], judged[0] / judged[1],
                       quiet[0] / quiet[1], inline[2], judged[2], judged[0] / judged[3]))
    bare_rate, inline_rate, judged_rate, quiet_rate, inline_taught, interventions, clock_rate = (
        np.array(column) for column in zip(*rounds))

    def ratios(rates: np.ndarray, reference: np.ndarray) -> str:
        ratio = rates / reference
        # (three decimals: the target is a third, and 0.33 printed may be below it)
        return f"median {np.median(ratio):.3f}, range {ratio.min():.3f}-{ratio.max():.3f}"

    print(f"Woods2, N = 800, {args.problems} problems, {args.repeats} rounds (best):")
    print(f"  bare step API loop                                   {bare_rate.max():10,.0f} "
          "steps/s")
    print(f"  taught inline, the same person without the scheduler {inline_rate.max():9,.0f} "
          f"steps/s  ({inline_taught[0]} taught steps)")
    print(f"  scheduled, simulated human in anytime teaching       {judged_rate.max():10,.0f} "
          f"steps/s  ({interventions[0]} interventions)")
    print(f"  scheduled, a teacher who never steps in              {quiet_rate.max():10,.0f} "
          "steps/s")
    print(f"  scheduled (simulated human) / bare, per round: {ratios(judged_rate, bare_rate)}"
          f"   (target: >= 1/3)")
    print(f"  the same, its part on the clock alone (the recording not closed): "
          f"{ratios(clock_rate, bare_rate)}")
    print(f"  scheduled (simulated human) / taught inline, per round: "
          f"{ratios(judged_rate, inline_rate)}")
    print(f"  without interventions / bare: {ratios(quiet_rate, bare_rate)}")


if __name__ == "__main__":
    main()
