"""The NASA-TLX workload questionnaire (Hart & Staveland 1988): six 0-100 scales.

Raw TLX is the mean of the six ratings. With the optional pairwise weighting the person also
picks, in each of the 15 pairs of scales, the one that contributed more to the workload; a
scale's weight is how often it was picked, and the weighted score is
``sum(weight x rating) / 15``.

:class:`Questionnaire` is the state of one filling-in, driven by commands (select a scale,
adjust it, choose in a pair, confirm): pure logic that the window draws and the tests drive.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from study.live.input import Command, Kind

SCALES = ("mental demand", "physical demand", "temporal demand", "performance", "effort",
          "frustration")
QUESTIONS = {
    "mental demand": "How mentally demanding was the task?",
    "physical demand": "How physically demanding was the task?",
    "temporal demand": "How hurried or rushed was the pace of the task?",
    "performance": "How successful were you in accomplishing what you were asked to do? "
                   "(0 perfect, 100 failure)",
    "effort": "How hard did you have to work to accomplish your level of performance?",
    "frustration": "How insecure, discouraged, irritated, stressed and annoyed were you?",
}
PAIRS = tuple(itertools.combinations(SCALES, 2))  # the 15 pairwise comparisons
STEP = 5


@dataclass
class Questionnaire:
    """One NASA-TLX filling-in; ``weighted`` adds the 15 pairwise comparisons."""

    weighted: bool = False
    ratings: dict[str, int] = field(default_factory=lambda: {s: 50 for s in SCALES})
    selected: int = 0
    stage: str = "ratings"  # then "pairs" (weighted), then "done"
    pair: int = 0
    choices: list[str] = field(default_factory=list)
    choice: int = 0  # 0 or 1: the side currently highlighted in the pair
    moved: set[str] = field(default_factory=set)
    """The scales the person set (moved at least once; the others stand at their start, 50)."""
    picked: bool = False  # a side of the current pair was chosen (W/E), not only confirmed
    unpicked: list[str] = field(default_factory=list)
    """The pairs confirmed without a side chosen in them ("a / b"): the first side was taken,
    which may be the person's answer or a pair passed over."""

    @property
    def done(self) -> bool:
        """Whether every answer is in."""
        return self.stage == "done"

    @property
    def rated(self) -> bool:
        """Whether the ratings were confirmed: the raw TLX is an answer, even if the pairs
        that follow are left unfinished."""
        return self.stage != "ratings"

    def apply(self, command: Command) -> None:
        """Move through the questionnaire: N/S select a scale, W/E (or +/-) adjust it, confirm
        goes on; in a pair W/E pick a side and confirm takes it."""
        if self.stage == "ratings":
            if command.kind is Kind.MOVE and command.direction in (0, 4):
                step = -1 if command.direction == 0 else 1
                self.selected = (self.selected + step) % len(SCALES)
            elif command.kind is Kind.MOVE and command.direction in (2, 6):
                self._adjust(STEP if command.direction == 2 else -STEP)
            elif command.kind is Kind.ADJUST:
                self._adjust(command.delta)
            elif command.kind is Kind.SELECT:
                self.selected = (self.selected + command.delta) % len(SCALES)
            elif command.kind is Kind.CONFIRM:
                self.stage = "pairs" if self.weighted else "done"
        elif self.stage == "pairs":
            if command.kind is Kind.MOVE and command.direction in (2, 6):
                self.choice = 1 if command.direction == 2 else 0
                self.picked = True
            elif command.kind is Kind.CONFIRM:
                self.choices.append(PAIRS[self.pair][self.choice])
                if not self.picked:
                    self.unpicked.append(" / ".join(PAIRS[self.pair]))
                self.pair += 1
                self.choice, self.picked = 0, False
                if self.pair == len(PAIRS):
                    self.stage = "done"

    def _adjust(self, delta: int) -> None:
        scale = SCALES[self.selected]
        self.ratings[scale] = max(0, min(100, self.ratings[scale] + delta))
        self.moved.add(scale)

    @property
    def unmoved(self) -> list[str]:
        """The scales never moved: a 50 there may be the person's answer or a skipped scale,
        so the record says which (no answer is forced either way)."""
        return [s for s in SCALES if s not in self.moved]

    @property
    def raw_tlx(self) -> float:
        """The mean of the six ratings."""
        return sum(self.ratings.values()) / len(SCALES)

    @property
    def weights(self) -> dict[str, int]:
        """How often each scale was picked in the pairs (sums to 15)."""
        return {s: self.choices.count(s) for s in SCALES}

    @property
    def weighted_tlx(self) -> float | None:
        """sum(weight x rating) / 15, when the pairs were answered."""
        if not self.weighted or len(self.choices) < len(PAIRS):
            return None
        w = self.weights
        return sum(w[s] * self.ratings[s] for s in SCALES) / len(PAIRS)

    def answers(self) -> dict:
        """Everything answered, for the session's record: with the pairs left unfinished
        (the person quit in them), no weights and no weighted TLX, and ``pairs_answered``
        says how far they went."""
        whole = self.weighted and len(self.choices) == len(PAIRS)
        return {"ratings": dict(self.ratings), "raw_tlx": self.raw_tlx,
                "weights": self.weights if whole else None,
                "weighted_tlx": self.weighted_tlx, "unmoved": self.unmoved,
                "unpicked": list(self.unpicked) if self.weighted else None,
                "pairs_answered": len(self.choices) if self.weighted else None}
