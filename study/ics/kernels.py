"""Compiled core of XCS: the population as arrays, and Butz & Wilson's procedures on them.

The population is a structure of arrays. Integer fields are rows of ``pop_i`` (shape
``(N_INT_ROWS, capacity)``), float fields rows of ``pop_f``; classifier ``k`` is column ``k``
and the live classifiers are columns ``0 .. meta[SIZE]-1`` (removal moves the last column into
the hole). A condition over ``L <= 62`` bits is two integers: ``CARE`` has a 1 where the bit is
specified, ``VALUE`` holds the specified bits (always ``VALUE & ~CARE == 0``), so a classifier
matches state ``s`` when ``s & CARE == VALUE``. Condition position 0 (leftmost, north's first
bit in Woods) is the most significant bit.

The sets [M], [A], [A]-1 and [M]-1 are rows of ``pop_i`` holding classifier indices; their
lengths live in ``meta``. Every removal from the population also removes the classifier from
every set, so no set ever points at a dead or reused column.

Scalars of the learner live in ``meta`` (int64) and ``fm`` (float64, followed by the
prediction array and its fitness sums); parameters in ``par`` (float64, see
:func:`study.ics.xcs.pack_params`). Each function takes these few arrays so that a call from
Python costs well under a microsecond; :func:`run_problem` runs a whole problem in one call by
chaining the same functions the step API calls one by one.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from study.ics.rng import below, uniform

#: Every kernel is cached on disk (no compile on later runs) and uses numpy's error model:
#: no zero-division checks in the hot loops (every division here has a non-zero divisor).
compiled = njit(cache=True, error_model="numpy")

# --- rows of pop_i ----------------------------------------------------------------------
CARE = 0
VALUE = 1
ACTION = 2
NUM = 3
EXP = 4
TS = 5
ORIGIN = 6
SET_M = 7
SET_A = 8
SET_PREV_A = 9
SET_PREV_M = 10
N_INT_ROWS = 11
N_FIELD_ROWS = 7  # rows CARE..ORIGIN are classifier fields; the rest are sets

# --- rows of pop_f ----------------------------------------------------------------------
PRED = 0
ERR = 1
FIT = 2
ASIZE = 3
SCRATCH = 4  # working space (deletion votes), not a classifier field
N_FLOAT_ROWS = 5
N_FLOAT_FIELDS = 4

# --- provenance -------------------------------------------------------------------------
ORIGIN_NONE = 0
ORIGIN_TAUGHT = 1
ORIGIN_DESCENDED = 2

# --- modes ------------------------------------------------------------------------------
MODE_EXPLORE = 0
MODE_EXPLOIT = 1
MODE_EVALUATE = 2
MODE_TEACH = 3  # teaching trials: updates, no GA, the configured (non-random) action selection

# --- meta (int64) -----------------------------------------------------------------------
SIZE = 0  # macroclassifiers
MICRO = 1  # sum of numerosities
TIME = 2  # learning steps so far (the GA's clock)
LEN_M = 3  # lengths of the set rows, in the order SET_M, SET_A, SET_PREV_A, SET_PREV_M
LEN_A = 4
LEN_PREV_A = 5
LEN_PREV_M = 6
STATE = 7
PREV_STATE = 8
ACTION_EXEC = 9
HAS_PREV = 10
MODE = 11
COVERED = 12  # classifiers made by covering in the last sense
MATCHED = 13  # size of [M] before covering in the last sense
STEPS = 14  # steps in the current problem
ERR_TERMS = 15
N_COVERED = 16  # cumulative counters, for summaries
N_GA = 17
N_DELETED = 18  # microclassifiers deleted
N_SUBSUMED = 19  # microclassifiers absorbed by subsumption
DECISION = 20  # the learner's chosen action in the last sense
TAUGHT_STEP = 21  # 1 when the current step is taught (set by rgc.teach, cleared by reinforce)
REWRITTEN = 22  # classifiers whose action the last instruction rewrote
TAUGHT_ADDED = 23  # 1 when the last instruction added a new taught rule
N_TAUGHT = 24  # cumulative taught steps
REPRESENTED = 25  # actions advocated in [M] (set with the prediction array)
N_META = 26

# --- fm (float64) -----------------------------------------------------------------------
PREV_REWARD = 0
PREV_PA_EXEC = 1
MAX_PA = 2
PA_EXEC = 3
ERR_SUM = 4
N_FM_SCALARS = 5  # then the prediction array (n_actions), then its fitness sums (n_actions)

# --- par (float64) ----------------------------------------------------------------------
P_N = 0
P_BETA = 1
P_GAMMA = 2
P_THETA_GA = 3
P_EPS0 = 4
P_ALPHA = 5
P_NU = 6
P_CHI = 7
P_MU = 8
P_DELTA = 9
P_THETA_DEL = 10
P_HASH = 11
P_PI = 12
P_EPSI = 13
P_FI = 14
P_THETA_SUB = 15
P_THETA_MNA = 16
P_EXPLR = 17
P_GA_SUB = 18
P_AS_SUB = 19
P_SELECTION = 20
P_TAU = 21
P_ACTION_SEL = 22
P_EXPLOIT_UPDATES = 23
P_UPDATE_ORDER = 24
P_GA_NICHE = 25
P_RANGE = 26
P_N_ACTIONS = 27
P_N_BITS = 28
P_R_TEACH = 29  # ICS parameters (study.ics.config.ICSConfig)
P_REWRITE = 30
P_REWRITTEN_TAUGHT = 31
P_CLUSTER = 32
P_HASH_TAUGHT = 33
N_PAR = 34


# ========================================================================================
# population bookkeeping
# ========================================================================================


@compiled
def popcount(x):
    """Number of 1 bits of a non-negative integer."""
    count = 0
    while x:
        x &= x - 1
        count += 1
    return count


@compiled
def add_classifier(pop_i, pop_f, meta, care, value, action, pred, err, fit, asize, ts, origin):
    """Append a new macroclassifier of numerosity 1; return its index."""
    k = meta[SIZE]
    pop_i[CARE, k] = care
    pop_i[VALUE, k] = value & care
    pop_i[ACTION, k] = action
    pop_i[NUM, k] = 1
    pop_i[EXP, k] = 0
    pop_i[TS, k] = ts
    pop_i[ORIGIN, k] = origin
    pop_f[PRED, k] = pred
    pop_f[ERR, k] = err
    pop_f[FIT, k] = fit
    pop_f[ASIZE, k] = asize
    meta[SIZE] = k + 1
    meta[MICRO] += 1
    return k


@compiled
def remove_macro(pop_i, pop_f, meta, k):
    """Remove classifier ``k`` (its numerosity already accounted for) and fix every set."""
    last = meta[SIZE] - 1
    if k != last:
        for row in range(N_FIELD_ROWS):
            pop_i[row, k] = pop_i[row, last]
        for row in range(N_FLOAT_FIELDS):
            pop_f[row, k] = pop_f[row, last]
    meta[SIZE] = last
    for s in range(4):
        row = SET_M + s
        length = meta[LEN_M + s]
        w = 0
        for j in range(length):
            e = pop_i[row, j]
            if e == k:
                continue
            if e == last:
                e = k
            pop_i[row, w] = e
            w += 1
        meta[LEN_M + s] = w


@compiled
def deletion_votes(pop_i, pop_f, meta, par, out):
    """Write every classifier's deletion vote into ``out``; return their sum.

    Butz & Wilson, DELETION VOTE: as * num, times meanF / (F/num) when the classifier is
    experienced (exp > theta_del) and its fitness per microclassifier is below delta * meanF.
    """
    n = meta[SIZE]
    num = pop_i[NUM]
    exp = pop_i[EXP]
    fit = pop_f[FIT]
    asize = pop_f[ASIZE]
    fit_sum = 0.0
    for k in range(n):
        fit_sum += fit[k]
    mean_fitness = fit_sum / meta[MICRO]
    theta_del = par[P_THETA_DEL]
    low = par[P_DELTA] * mean_fitness
    total = 0.0
    for k in range(n):
        vote = asize[k] * num[k]
        # F/num < delta * meanF; F > 0 always, so the division is safe.
        if exp[k] > theta_del and fit[k] < low * num[k]:
            vote = vote * mean_fitness * num[k] / fit[k]
        out[k] = vote
        total += vote
    return total


@compiled
def delete_from_population(pop_i, pop_f, meta, par, rng):
    """Delete microclassifiers by roulette on deletion votes until the population fits N."""
    limit = np.int64(par[P_N])
    votes = pop_f[SCRATCH]
    while meta[MICRO] > limit:
        n = meta[SIZE]
        point = uniform(rng) * deletion_votes(pop_i, pop_f, meta, par, votes)
        acc = 0.0
        victim = n - 1
        for k in range(n):
            acc += votes[k]
            if acc > point:
                victim = k
                break
        pop_i[NUM, victim] -= 1
        meta[MICRO] -= 1
        meta[N_DELETED] += 1
        if pop_i[NUM, victim] == 0:
            remove_macro(pop_i, pop_f, meta, victim)


@compiled
def insert_in_population(pop_i, pop_f, meta, care, value, action, pred, err, fit, asize, ts,
                         origin):
    """Add a classifier, or raise the numerosity of an identical one; return its index."""
    value = value & care
    cares = pop_i[CARE]
    values = pop_i[VALUE]
    actions = pop_i[ACTION]
    for k in range(meta[SIZE]):
        if cares[k] == care and values[k] == value and actions[k] == action:
            pop_i[NUM, k] += 1
            meta[MICRO] += 1
            return k
    return add_classifier(pop_i, pop_f, meta, care, value, action, pred, err, fit, asize, ts,
                          origin)


# ========================================================================================
# match set, covering, prediction array, action selection
# ========================================================================================


@compiled
def count_origins(pop_i, meta, out):
    """``out[o]``: macroclassifiers of origin ``o``; ``out[3 + o]``: their numerosity."""
    for i in range(6):
        out[i] = 0
    origin = pop_i[ORIGIN]
    num = pop_i[NUM]
    for k in range(meta[SIZE]):
        out[origin[k]] += 1
        out[3 + origin[k]] += num[k]


@compiled
def match(pop_i, meta, state):
    """Fill [M] with the classifiers whose condition matches ``state``; return its size."""
    m = 0
    cares = pop_i[CARE]
    values = pop_i[VALUE]
    members = pop_i[SET_M]
    for k in range(meta[SIZE]):
        if state & cares[k] == values[k]:
            members[m] = k
            m += 1
    meta[LEN_M] = m
    return m


@compiled
def random_care(rng, n_bits, p_hash):
    """A condition mask with each bit a don't-care with probability ``p_hash``."""
    care = 0
    for b in range(n_bits):
        if uniform(rng) >= p_hash:
            care |= 1 << b
    return care


@compiled
def prediction_array(pop_i, pop_f, meta, fm, par):
    """Fitness-weighted prediction per action from [M]; NaN marks an action with no classifier."""
    n_actions = np.int64(par[P_N_ACTIONS])
    pa0 = N_FM_SCALARS
    fs0 = N_FM_SCALARS + n_actions
    for a in range(n_actions):
        fm[pa0 + a] = 0.0
        fm[fs0 + a] = 0.0
    members = pop_i[SET_M]
    actions = pop_i[ACTION]
    preds = pop_f[PRED]
    fits = pop_f[FIT]
    for j in range(meta[LEN_M]):
        k = members[j]
        a = actions[k]
        fm[pa0 + a] += preds[k] * fits[k]
        fm[fs0 + a] += fits[k]
    # Fitness stays > 0 (f_i > 0, updates move it toward a positive share), so a zero sum
    # means no classifier advocates the action.
    best = -np.inf
    represented = 0
    for a in range(n_actions):
        if fm[fs0 + a] > 0.0:
            represented += 1
            fm[pa0 + a] /= fm[fs0 + a]
            if fm[pa0 + a] > best:
                best = fm[pa0 + a]
        else:
            fm[pa0 + a] = np.nan
    fm[MAX_PA] = best if best > -np.inf else 0.0
    meta[REPRESENTED] = represented


@compiled
def cover_match_set(pop_i, pop_f, meta, par, rng):
    """Cover the formed [M] (of ``meta[STATE]``) while it holds fewer than theta_mna actions.

    Butz & Wilson, the covering loop of GENERATE MATCH SET: each covering classifier is added,
    the population is trimmed to N, and [M] is formed again (the deletion may have hit a
    member). Returns how many classifiers were made; the prediction array is the caller's.
    """
    state = meta[STATE]
    m = meta[LEN_M]
    n_actions = np.int64(par[P_N_ACTIONS])
    theta_mna = min(np.int64(par[P_THETA_MNA]), n_actions)
    covered = 0
    while True:
        present = 0
        for j in range(m):
            present |= 1 << pop_i[ACTION, pop_i[SET_M, j]]
        n_present = popcount(present)
        if n_present >= theta_mna:
            break
        pick = below(rng, n_actions - n_present)
        action = 0
        for a in range(n_actions):
            if not present & (1 << a):
                if pick == 0:
                    action = a
                    break
                pick -= 1
        care = random_care(rng, np.int64(par[P_N_BITS]), par[P_HASH])
        add_classifier(pop_i, pop_f, meta, care, state & care, action, par[P_PI],
                       par[P_EPSI], par[P_FI], 1.0, meta[TIME], ORIGIN_NONE)
        covered += 1
        delete_from_population(pop_i, pop_f, meta, par, rng)
        m = match(pop_i, meta, state)
    meta[COVERED] = covered
    meta[N_COVERED] += covered
    return covered


@compiled
def generate_match_set(pop_i, pop_f, meta, fm, par, rng, state, allow_cover):
    """[M] for ``state``, covered (with ``allow_cover``, see :func:`cover_match_set`), then the
    prediction array."""
    meta[STATE] = state
    meta[MATCHED] = match(pop_i, meta, state)
    meta[COVERED] = 0
    covered = cover_match_set(pop_i, pop_f, meta, par, rng) if allow_cover else 0
    prediction_array(pop_i, pop_f, meta, fm, par)
    return covered


@compiled
def cover_sensed(pop_i, pop_f, meta, fm, par, rng):
    """Cover the [M] that a step sensed without covering, keeping the decision made from it.

    The step stays the one sensed: no new match, no new action selection, so no random draws
    but covering's. The prediction array is recomputed only when covering added classifiers.
    """
    covered = cover_match_set(pop_i, pop_f, meta, par, rng)
    if covered:
        prediction_array(pop_i, pop_f, meta, fm, par)
    return covered


@compiled
def _random_represented_action(fm, n_actions, rng):
    represented = 0
    for a in range(n_actions):
        if not np.isnan(fm[N_FM_SCALARS + a]):
            represented += 1
    if represented == 0:
        return below(rng, n_actions)
    pick = below(rng, represented)
    for a in range(n_actions):
        if not np.isnan(fm[N_FM_SCALARS + a]):
            if pick == 0:
                return a
            pick -= 1
    return n_actions - 1


@compiled
def _best_action(fm, n_actions, rng):
    best = -np.inf
    ties = 0
    for a in range(n_actions):
        v = fm[N_FM_SCALARS + a]
        if np.isnan(v):
            continue
        if v > best:
            best = v
            ties = 1
        elif v == best:
            ties += 1
    if ties == 0:
        return below(rng, n_actions)
    pick = below(rng, ties) if ties > 1 else 0
    for a in range(n_actions):
        if fm[N_FM_SCALARS + a] == best:
            if pick == 0:
                return a
            pick -= 1
    return n_actions - 1


@compiled
def _roulette_action(fm, n_actions, rng):
    total = 0.0
    for a in range(n_actions):
        v = fm[N_FM_SCALARS + a]
        if not np.isnan(v) and v > 0.0:
            total += v
    if total <= 0.0:
        return _random_represented_action(fm, n_actions, rng)
    point = uniform(rng) * total
    acc = 0.0
    last = 0
    for a in range(n_actions):
        v = fm[N_FM_SCALARS + a]
        if not np.isnan(v) and v > 0.0:
            acc += v
            last = a
            if acc > point:
                return a
    return last


@compiled
def select_action(meta, fm, par, rng):
    """Choose an action from the prediction array according to the mode.

    Explore: with probability p_explr a random represented action, else as exploit. Exploit and
    evaluate: the best action (ties broken at random) or roulette on predictions.
    """
    n_actions = np.int64(par[P_N_ACTIONS])
    if meta[MODE] == MODE_EXPLORE and uniform(rng) < par[P_EXPLR]:
        return _random_represented_action(fm, n_actions, rng)
    if np.int64(par[P_ACTION_SEL]) == 1:
        return _roulette_action(fm, n_actions, rng)
    return _best_action(fm, n_actions, rng)


@compiled
def sense(pop_i, pop_f, meta, fm, par, rng, state, allow_cover):
    """One decision: [M] with covering, the prediction array and the chosen action.

    ICS step 2 and XCS's first half-step in one compiled call (one call per step fewer from
    Python); the choice is kept in ``meta[DECISION]`` and returned.
    """
    generate_match_set(pop_i, pop_f, meta, fm, par, rng, state, allow_cover)
    action = select_action(meta, fm, par, rng)
    meta[DECISION] = action
    return action


@compiled
def form_action_set(pop_i, meta, action):
    """[A]: the members of [M] that advocate ``action``."""
    k = 0
    for j in range(meta[LEN_M]):
        c = pop_i[SET_M, j]
        if pop_i[ACTION, c] == action:
            pop_i[SET_A, k] = c
            k += 1
    meta[LEN_A] = k
    return k


# ========================================================================================
# reinforcement: MAM updates, fitness, subsumption
# ========================================================================================


@compiled
def update_set(pop_i, pop_f, meta, par, rng, row, target):
    """Butz & Wilson, UPDATE SET: experience, prediction, error, set size, then fitness."""
    length = meta[LEN_M + row - SET_M]
    if length == 0:
        return
    members = pop_i[row]
    num = pop_i[NUM]
    exp = pop_i[EXP]
    pred = pop_f[PRED]
    err = pop_f[ERR]
    asize = pop_f[ASIZE]
    beta = par[P_BETA]
    error_first = np.int64(par[P_UPDATE_ORDER]) == 1
    num_sum = 0
    for j in range(length):
        num_sum += num[members[j]]
    for j in range(length):
        k = members[j]
        exp[k] += 1
        # MAM: plain averaging while exp < 1/beta, then the fixed rate beta.
        rate = 1.0 / exp[k] if exp[k] < 1.0 / beta else beta
        if error_first:
            err[k] += rate * (abs(target - pred[k]) - err[k])
            pred[k] += rate * (target - pred[k])
        else:
            pred[k] += rate * (target - pred[k])
            err[k] += rate * (abs(target - pred[k]) - err[k])
        asize[k] += rate * (num_sum - asize[k])
    update_fitness(pop_i, pop_f, meta, par, row)
    if par[P_AS_SUB] > 0.0:
        action_set_subsumption(pop_i, pop_f, meta, par, rng, row)


@compiled
def update_fitness(pop_i, pop_f, meta, par, row):
    """Fitness moves toward each member's share of the set's accuracy (kappa * num)."""
    length = meta[LEN_M + row - SET_M]
    members = pop_i[row]
    num = pop_i[NUM]
    err = pop_f[ERR]
    fit = pop_f[FIT]
    kappa = pop_f[SCRATCH]  # indexed by set position, not by classifier
    eps0 = par[P_EPS0]
    alpha = par[P_ALPHA]
    nu = par[P_NU]
    accuracy_sum = 0.0
    for j in range(length):
        k = members[j]
        kappa[j] = 1.0 if err[k] < eps0 else alpha * (err[k] / eps0) ** (-nu)
        accuracy_sum += kappa[j] * num[k]
    beta = par[P_BETA]
    for j in range(length):
        k = members[j]
        fit[k] += beta * (kappa[j] * num[k] / accuracy_sum - fit[k])


@compiled
def could_subsume(pop_i, pop_f, par, k):
    """Experienced (exp > theta_sub) and accurate (epsilon < epsilon_0)."""
    return pop_i[EXP, k] > par[P_THETA_SUB] and pop_f[ERR, k] < par[P_EPS0]


@compiled
def is_more_general(care_g, value_g, care_s, value_s):
    """General has strictly fewer specified bits, and agrees on every bit it specifies."""
    if care_g & ~care_s:
        return False
    if care_g == care_s:
        return False
    return (value_s & care_g) == value_g


@compiled
def action_set_subsumption(pop_i, pop_f, meta, par, rng, row):
    """The most general subsumer of the set absorbs every member it is more general than."""
    length = meta[LEN_M + row - SET_M]
    members = pop_i[row]
    num = pop_i[NUM]
    exp = pop_i[EXP]
    care = pop_i[CARE]
    value = pop_i[VALUE]
    err = pop_f[ERR]
    theta_sub = par[P_THETA_SUB]
    eps0 = par[P_EPS0]
    best = -1
    best_spec = 0
    for j in range(length):
        k = members[j]
        if exp[k] > theta_sub and err[k] < eps0:
            spec = popcount(care[k])
            if best < 0 or spec < best_spec or (spec == best_spec and uniform(rng) < 0.5):
                best = k
                best_spec = spec
    if best < 0:
        return
    absorbed = False
    for j in range(length):
        k = members[j]
        if k != best and is_more_general(care[best], value[best], care[k], value[k]):
            num[best] += num[k]
            meta[N_SUBSUMED] += num[k]
            num[k] = 0
            absorbed = True
    while absorbed:
        # Remove the absorbed from the highest index down: removal moves the last classifier
        # into the hole, and the last one is then never one still waiting to be removed.
        highest = -1
        for j in range(meta[LEN_M + row - SET_M]):
            k = members[j]
            if num[k] == 0 and k > highest:
                highest = k
        if highest < 0:
            break
        remove_macro(pop_i, pop_f, meta, highest)


# ========================================================================================
# genetic algorithm
# ========================================================================================


@compiled
def _select_roulette(pop_i, pop_f, row, length, rng):
    total = 0.0
    for j in range(length):
        total += pop_f[FIT, pop_i[row, j]]
    point = uniform(rng) * total
    acc = 0.0
    for j in range(length):
        k = pop_i[row, j]
        acc += pop_f[FIT, k]
        if acc > point:
            return k
    return pop_i[row, length - 1]


@compiled
def _select_tournament(pop_i, pop_f, row, length, rng, tau):
    # Each microclassifier enters with probability tau; a macroclassifier enters when any of
    # its copies does, i.e. with probability 1 - (1 - tau) ** num. Best micro-fitness wins.
    while True:
        best = -1
        best_fit = 0.0
        for j in range(length):
            k = pop_i[row, j]
            if uniform(rng) < 1.0 - (1.0 - tau) ** pop_i[NUM, k]:
                micro_fit = pop_f[FIT, k] / pop_i[NUM, k]
                if best < 0 or micro_fit > best_fit:
                    best = k
                    best_fit = micro_fit
        if best >= 0:
            return best


@compiled
def select_parent(pop_i, pop_f, par, rng, row, length):
    """One parent from the niche, by roulette on fitness or by tournament."""
    if np.int64(par[P_SELECTION]) == 1:
        return _select_tournament(pop_i, pop_f, row, length, rng, par[P_TAU])
    return _select_roulette(pop_i, pop_f, row, length, rng)


@compiled
def mutate(care, value, action, state, rng, mu, n_bits, n_actions):
    """Niche mutation: a specified bit becomes #, a # takes the state's bit; the action may
    change to another one. The child still matches ``state``."""
    for b in range(n_bits):
        if uniform(rng) < mu:
            bit = 1 << b
            if care & bit:
                care &= ~bit
                value &= ~bit
            else:
                care |= bit
                value |= state & bit
    if uniform(rng) < mu and n_actions > 1:
        other = below(rng, n_actions - 1)
        action = other if other < action else other + 1
    return care, value, action


@compiled
def _does_subsume(pop_i, pop_f, par, k, care, value, action):
    return (pop_i[ACTION, k] == action and could_subsume(pop_i, pop_f, par, k)
            and is_more_general(pop_i[CARE, k], pop_i[VALUE, k], care, value))


@compiled
def _place_child(pop_i, pop_f, meta, par, p1, p2, care, value, action, pred, err, fit, asize,
                 origin):
    if par[P_GA_SUB] > 0.0:
        for parent in (p1, p2):
            if _does_subsume(pop_i, pop_f, par, parent, care, value, action):
                pop_i[NUM, parent] += 1
                meta[MICRO] += 1
                meta[N_SUBSUMED] += 1
                return
    insert_in_population(pop_i, pop_f, meta, care, value, action, pred, err, fit, asize,
                         meta[TIME], origin)


@compiled
def run_ga(pop_i, pop_f, meta, par, rng, row, state):
    """Butz & Wilson, RUN GA, on the niche in set row ``row`` for ``state``.

    Runs when the niche's numerosity-weighted mean time stamp is more than theta_GA steps old.
    Offspring copy their parent (fitness per microclassifier), take the parents' mean p, epsilon
    and F when crossed, get 0.1 x fitness, mutate within the niche, and are subsumed by a
    parent or inserted. Both children are placed before the population is trimmed to N, so a
    deletion can never remove a parent that the second child's subsumption test still needs.
    """
    length = meta[LEN_M + row - SET_M]
    if length == 0:
        return
    t = meta[TIME]
    members = pop_i[row]
    ts = pop_i[TS]
    num = pop_i[NUM]
    ts_sum = 0.0
    num_sum = 0
    for j in range(length):
        k = members[j]
        ts_sum += ts[k] * num[k]
        num_sum += num[k]
    if t - ts_sum / num_sum <= par[P_THETA_GA]:
        return
    for j in range(length):
        ts[members[j]] = t
    meta[N_GA] += 1
    p1 = select_parent(pop_i, pop_f, par, rng, row, length)
    p2 = select_parent(pop_i, pop_f, par, rng, row, length)
    n_bits = np.int64(par[P_N_BITS])
    n_actions = np.int64(par[P_N_ACTIONS])

    care1, value1, action1 = pop_i[CARE, p1], pop_i[VALUE, p1], pop_i[ACTION, p1]
    care2, value2, action2 = pop_i[CARE, p2], pop_i[VALUE, p2], pop_i[ACTION, p2]
    pred1, err1 = pop_f[PRED, p1], pop_f[ERR, p1]
    pred2, err2 = pop_f[PRED, p2], pop_f[ERR, p2]
    fit1 = pop_f[FIT, p1] / pop_i[NUM, p1]
    fit2 = pop_f[FIT, p2] / pop_i[NUM, p2]
    taught1 = pop_i[ORIGIN, p1] != ORIGIN_NONE
    taught2 = pop_i[ORIGIN, p2] != ORIGIN_NONE
    if uniform(rng) < par[P_CHI]:
        x = below(rng, n_bits + 1)
        y = below(rng, n_bits + 1)
        if x > y:
            x, y = y, x
        # positions x..y-1 counted from the left are bits n_bits-y .. n_bits-x-1
        mask = ((1 << (y - x)) - 1) << (n_bits - y)
        swap_care = (care1 ^ care2) & mask
        swap_value = (value1 ^ value2) & mask
        care1 ^= swap_care
        care2 ^= swap_care
        value1 ^= swap_value
        value2 ^= swap_value
        pred1 = pred2 = (pred1 + pred2) / 2.0
        err1 = err2 = (err1 + err2) / 2.0
        fit1 = fit2 = (fit1 + fit2) / 2.0
        taught1 = taught2 = taught1 or taught2
    fit1 *= 0.1
    fit2 *= 0.1
    care1, value1, action1 = mutate(care1, value1, action1, state, rng, par[P_MU], n_bits,
                                    n_actions)
    care2, value2, action2 = mutate(care2, value2, action2, state, rng, par[P_MU], n_bits,
                                    n_actions)
    origin1 = ORIGIN_DESCENDED if taught1 else ORIGIN_NONE
    origin2 = ORIGIN_DESCENDED if taught2 else ORIGIN_NONE
    _place_child(pop_i, pop_f, meta, par, p1, p2, care1, value1, action1, pred1, err1, fit1,
                 pop_f[ASIZE, p1], origin1)
    _place_child(pop_i, pop_f, meta, par, p1, p2, care2, value2, action2, pred2, err2, fit2,
                 pop_f[ASIZE, p2], origin2)
    delete_from_population(pop_i, pop_f, meta, par, rng)


# ========================================================================================
# the multi-step loop
# ========================================================================================


@compiled
def begin_problem(meta, fm, mode):
    """Start a problem in ``mode``: no previous action set, error accumulators at zero."""
    meta[MODE] = mode
    meta[HAS_PREV] = 0
    meta[LEN_PREV_A] = 0
    meta[LEN_PREV_M] = 0
    meta[STEPS] = 0
    meta[ERR_TERMS] = 0
    meta[TAUGHT_STEP] = 0
    fm[ERR_SUM] = 0.0


@compiled
def _copy_set(pop_i, meta, src, dst):
    length = meta[LEN_M + src - SET_M]
    for j in range(length):
        pop_i[dst, j] = pop_i[src, j]
    meta[LEN_M + dst - SET_M] = length


@compiled
def reinforce(pop_i, pop_f, meta, fm, par, rng, reward, terminal):
    """After the executed action (``meta[ACTION_EXEC]``) earned ``reward``.

    Butz & Wilson's multi-step order: form [A]; update [A]-1 toward
    P = r_-1 + gamma * max PA(t) (the *current* array) and run the GA there with the previous
    state; on the last step update [A] toward r and run the GA on it. The system error terms of
    Wilson (1995) are accumulated on the way. Exploit problems never run the GA; evaluate mode
    never alters the population.
    """
    mode = meta[MODE]
    learn = (mode == MODE_EXPLORE or mode == MODE_TEACH
             or (mode == MODE_EXPLOIT and par[P_EXPLOIT_UPDATES] > 0.0))
    evolve = mode == MODE_EXPLORE
    taught = meta[TAUGHT_STEP] == 1
    on_match_set = np.int64(par[P_GA_NICHE]) == 1
    action = meta[ACTION_EXEC]
    form_action_set(pop_i, meta, action)
    pa_exec = fm[N_FM_SCALARS + action]
    if np.isnan(pa_exec):
        pa_exec = 0.0
    fm[PA_EXEC] = pa_exec
    scale = par[P_RANGE]
    if meta[HAS_PREV]:
        target = fm[PREV_REWARD] + par[P_GAMMA] * fm[MAX_PA]
        fm[ERR_SUM] += abs(target - fm[PREV_PA_EXEC]) / scale
        meta[ERR_TERMS] += 1
        if learn:
            update_set(pop_i, pop_f, meta, par, rng, SET_PREV_A, target)
            if evolve:
                niche = SET_PREV_M if on_match_set else SET_PREV_A
                run_ga(pop_i, pop_f, meta, par, rng, niche, meta[PREV_STATE])
    if taught:
        # ICS step 4: a taught step's [A] receives r_teach at once, with no GA; the payoff
        # chain restarts after it (the instruction, not the next state, values this step).
        fm[ERR_SUM] += abs(par[P_R_TEACH] - pa_exec) / scale
        meta[ERR_TERMS] += 1
        update_set(pop_i, pop_f, meta, par, rng, SET_A, par[P_R_TEACH])
        meta[TAUGHT_STEP] = 0
        meta[HAS_PREV] = 0
        meta[LEN_PREV_A] = 0
        meta[LEN_PREV_M] = 0
    elif terminal:
        fm[ERR_SUM] += abs(reward - pa_exec) / scale
        meta[ERR_TERMS] += 1
        if learn:
            update_set(pop_i, pop_f, meta, par, rng, SET_A, reward)
            if evolve:
                niche = SET_M if on_match_set else SET_A
                run_ga(pop_i, pop_f, meta, par, rng, niche, meta[STATE])
        meta[HAS_PREV] = 0
        meta[LEN_PREV_A] = 0
        meta[LEN_PREV_M] = 0
    else:
        _copy_set(pop_i, meta, SET_A, SET_PREV_A)
        if on_match_set:
            _copy_set(pop_i, meta, SET_M, SET_PREV_M)
        fm[PREV_REWARD] = reward
        fm[PREV_PA_EXEC] = pa_exec
        meta[PREV_STATE] = meta[STATE]
        meta[HAS_PREV] = 1
    meta[STEPS] += 1
    if mode == MODE_EXPLORE:
        # The GA's clock counts explore steps only, as in the reference code (XCSJava).
        meta[TIME] += 1


#: Columns of a problem's integer trace (one row per step).
TRACE_CELL = 0
TRACE_OBSERVATION = 1
TRACE_ACTION = 2
TRACE_MOVED_TO = 3
TRACE_COVERED = 4
N_TRACE_INTS = 5


@compiled
def run_problem(pop_i, pop_f, meta, fm, par, rng, sensors, moves, food, start, max_steps,
                food_reward, mode, trace_i, trace_f):
    """A whole problem from cell ``start`` in one call; return ``(steps, final cell)``.

    Exactly the step API's sequence (sense, decide, act, world move, reward) with the world's
    tables, so both paths give identical results for the same seed. With trace arrays of at
    least ``max_steps`` rows, each step's cell, observation, action, cell moved to and
    covering count go into ``trace_i``, its reward and prediction array into ``trace_f``
    (writing them changes nothing else).
    """
    begin_problem(meta, fm, mode)
    allow_cover = mode != MODE_EVALUATE
    tracing = trace_i.shape[0] >= max_steps
    n_actions = np.int64(par[P_N_ACTIONS])
    cell = start
    steps = 0
    while True:
        observation = sensors[cell]
        action = sense(pop_i, pop_f, meta, fm, par, rng, observation, allow_cover)
        meta[ACTION_EXEC] = action
        if tracing:
            trace_i[steps, TRACE_CELL] = cell
            trace_i[steps, TRACE_OBSERVATION] = observation
            trace_i[steps, TRACE_ACTION] = action
            trace_i[steps, TRACE_COVERED] = meta[COVERED]
            for a in range(n_actions):
                trace_f[steps, 1 + a] = fm[N_FM_SCALARS + a]
        cell = moves[cell, action]
        terminal = food[cell]
        reward = food_reward if terminal else 0.0
        if tracing:
            trace_i[steps, TRACE_MOVED_TO] = cell
            trace_f[steps, 0] = reward
        steps += 1
        reinforce(pop_i, pop_f, meta, fm, par, rng, reward, terminal)
        if terminal or steps >= max_steps:
            break
    return steps, cell
