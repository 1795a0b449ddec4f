"""The ICS Rule Generation Component (Katagami & Yamada, section 3.2), compiled.

After the learner has sensed X (its [M], prediction array and choice a_j), an instruction a_t:

* step 3 - if a_j != a_t, the classifiers of [M] that advocate a_j get the action a_t
  (``Rewrite.ADVOCATES``; a rewritten classifier identical to an existing advocate of a_t merges
  into it as numerosity);
* teaching-mode steps 4-5 - if no rule of the same cluster exists, the taught rule (condition X,
  generalised with ``p_hash_taught``; action a_t; prediction r_teach) is added to the population
  and to [M]; otherwise the existing rules are reinforced by the step's r_teach update.

The Reinforcement Component's side is in :func:`study.ics.kernels.reinforce`: a taught step's
[A] is updated toward r_teach at once. docs/ics.md sets each choice beside the paper's text.
"""

from __future__ import annotations

import numpy as np

from study.ics.kernels import (
    ACTION,
    CARE,
    DECISION,
    LEN_M,
    LEN_PREV_A,
    N_TAUGHT,
    NUM,
    ORIGIN,
    ORIGIN_TAUGHT,
    P_CLUSTER,
    P_EPSI,
    P_FI,
    P_HASH_TAUGHT,
    P_N_BITS,
    P_R_TEACH,
    P_REWRITE,
    P_REWRITTEN_TAUGHT,
    REWRITTEN,
    SET_M,
    SET_PREV_A,
    SIZE,
    STATE,
    TAUGHT_ADDED,
    TAUGHT_STEP,
    TIME,
    VALUE,
    add_classifier,
    compiled,
    delete_from_population,
    random_care,
    remove_macro,
)


@compiled
def rewrite_advocates(pop_i, pop_f, meta, par, decided, taught):
    """ICS step 3 on [M]; return how many classifiers were rewritten (merged ones included)."""
    members = pop_i[SET_M]
    actions = pop_i[ACTION]
    care = pop_i[CARE]
    value = pop_i[VALUE]
    num = pop_i[NUM]
    length = meta[LEN_M]
    mark_taught = par[P_REWRITTEN_TAUGHT] > 0.0
    rewritten = 0
    merged = False
    changed = np.zeros(meta[SIZE], np.bool_)
    for j in range(length):
        k = members[j]
        if actions[k] != decided:
            continue
        rewritten += 1
        changed[k] = True
        twin = -1
        for i in range(length):
            e = members[i]
            if actions[e] == taught and care[e] == care[k] and value[e] == value[k]:
                twin = e
                break
        if twin >= 0:
            # The rule would exist twice: the existing one keeps its parameters and origin.
            num[twin] += num[k]
            num[k] = 0
            merged = True
        else:
            actions[k] = taught
            if mark_taught:
                pop_i[ORIGIN, k] = ORIGIN_TAUGHT
    # A rewritten classifier of the previous step's [A] no longer advocates that step's
    # action: it leaves [A]-1, which this step's reinforcement updates toward the previous
    # payoff - and whose subsumption, which assumes one action, would let it absorb the rules
    # that still advocate it.
    kept = 0
    for j in range(meta[LEN_PREV_A]):
        e = pop_i[SET_PREV_A, j]
        if not changed[e]:
            pop_i[SET_PREV_A, kept] = e
            kept += 1
    meta[LEN_PREV_A] = kept
    while merged:
        # Remove from the highest index down (see kernels.action_set_subsumption).
        highest = -1
        for j in range(meta[LEN_M]):
            k = members[j]
            if num[k] == 0 and k > highest:
                highest = k
        if highest < 0:
            break
        remove_macro(pop_i, pop_f, meta, highest)
    return rewritten


@compiled
def teach(pop_i, pop_f, meta, fm, par, rng, taught):
    """Apply instruction ``taught`` to the sensed step (ICS steps 3-5); the step's reinforcement
    then gives [A] the reward r_teach. Return 1 when a new taught rule was added, else 0."""
    rewritten = 0
    decided = meta[DECISION]
    if np.int64(par[P_REWRITE]) == 0 and decided != taught:
        rewritten = rewrite_advocates(pop_i, pop_f, meta, par, decided, taught)
    n_bits = np.int64(par[P_N_BITS])
    if par[P_HASH_TAUGHT] > 0.0:
        care = random_care(rng, n_bits, par[P_HASH_TAUGHT])
    else:
        care = (1 << n_bits) - 1
    value = meta[STATE] & care
    by_condition = np.int64(par[P_CLUSTER]) == 0
    members = pop_i[SET_M]
    actions = pop_i[ACTION]
    exists = False
    for j in range(meta[LEN_M]):
        k = members[j]
        if actions[k] == taught and (not by_condition or (pop_i[CARE, k] == care
                                                          and pop_i[VALUE, k] == value)):
            exists = True
            break
    added = 0
    if not exists:
        k = add_classifier(pop_i, pop_f, meta, care, value, taught, par[P_R_TEACH], par[P_EPSI],
                           par[P_FI], 1.0, meta[TIME], ORIGIN_TAUGHT)
        members[meta[LEN_M]] = k
        meta[LEN_M] += 1
        added = 1
        delete_from_population(pop_i, pop_f, meta, par, rng)
    meta[REWRITTEN] = rewritten
    meta[TAUGHT_ADDED] = added
    meta[TAUGHT_STEP] = 1
    meta[N_TAUGHT] += 1
    return added
