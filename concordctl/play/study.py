"""A human study (``play study STUDY.yaml``): each participant plays with the agents of several methods
in a counterbalanced order, says which of their last two partners they preferred, and may rate each.

The spec (YAML)::

    name: pilot                      # the folder: <out>/<name>/
    layout: cramped_room
    horizon: 400                     # steps per game
    tick_rate: 6                     # steps per second
    out: play-data
    games_per_partner: 1
    rating: true                     # a 1-5 rating of each partner (optional)
    partners:                        # the methods, in the Latin square's order
      - {method: Concord, run: results/quickstart__concord__s0}
      - {method: Vanilla, run: results/quickstart__vanilla__s0}
      - {method: Script, zoo: zoo/cramped_room.h5, id: cramped_room/script-all}

Order: the n-th participant to arrive (0-based) plays the methods in row ``n mod m`` of a balanced
Latin square over the m methods (Williams' design: every method comes equally often in each position
and, for even m, follows every other method equally often). Partners are shown as "Partner A, B, C"
in the order met; the page never names a method.

After every game with the second, third, ... partner (the last game with it), the participant
answers which of the last two partners they preferred (and, with ``rating``, rates the one just met).

Saved in ``<out>/<name>/``: each game (``<game>.h5``, as ``play serve`` records them, with the
method in ``partner``), ``participants.json`` (participant id -> Latin-square row, the arrival
order), and ``answers/<participant>.json`` (the order of the methods, the games played and every
answer). All written atomically. A participant's progress is rebuilt from these files, so a study
stopped (the server killed) goes on where each participant was when it is served again; a browser
that comes back (its participant id is kept in the page's storage) continues its own protocol.
"""

from __future__ import annotations

import re
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from concordctl.errors import ConcordError
from concordctl.fileio import read_json, write_json

__all__ = ["StudySpec", "Study", "load_study", "latin_square"]

_NAME = re.compile(r"^[A-Za-z0-9_.+-]+$")
_KEYS = {"name", "layout", "horizon", "tick_rate", "out", "games_per_partner", "rating", "partners", "seed"}


def latin_square(m: int) -> list[list[int]]:
    """A balanced (Williams) Latin square: m rows for even m, 2m for odd m (each row and its mirror)."""
    first = [0]
    lo, hi = 1, m - 1
    for k in range(1, m):
        if k % 2:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
    rows = [[(x + r) % m for x in first] for r in range(m)]
    if m % 2:
        rows += [list(reversed(r)) for r in rows]
    return rows


@dataclass
class StudySpec:
    path: Path
    name: str
    layout: str
    horizon: int
    tick_rate: float
    out: Path
    games_per_partner: int
    rating: bool
    partners: list[dict]
    seed: int = 0

    @property
    def folder(self) -> Path:
        return self.out / self.name

    @property
    def methods(self) -> list[str]:
        return [p["method"] for p in self.partners]


def load_study(path: Path) -> StudySpec:
    from concordctl.fileio import read_yaml

    path = Path(path)
    raw = read_yaml(path, "study file")  # the one YAML reader: not found, not UTF-8, malformed, alias bombs
    if not isinstance(raw, dict):
        raise ConcordError(f"{path}: a study is a mapping with name, layout, partners, ...")
    unknown = set(raw) - _KEYS
    if unknown:
        raise ConcordError(f"{path}: unknown field {sorted(unknown)[0]!r}; allowed: {', '.join(sorted(_KEYS))}")

    def field(key, kind, default=None, check=None, allowed=""):
        v = raw.get(key, default)
        if v is None or not isinstance(v, kind) or isinstance(v, bool) and kind is not bool or (check and not check(v)):
            raise ConcordError(f"{path}: field {key!r} is {v!r}; allowed: {allowed}")
        return v

    name = field("name", str, None, _NAME.fullmatch, "letters, digits and _ . + -")
    layout = field("layout", str, "cramped_room", None, "a layout name")
    horizon = field("horizon", int, 400, lambda v: v >= 1, "a positive integer")
    tick_rate = float(field("tick_rate", (int, float), 6, lambda v: 0 < v <= 60, "above 0 and at most 60"))
    out = Path(field("out", str, "play-data", None, "a folder"))
    if not out.is_absolute():
        out = path.parent / out
    gpp = field("games_per_partner", int, 1, lambda v: v >= 1, "a positive integer")
    rating = field("rating", bool, False, None, "true or false")
    seed = field("seed", int, 0, None, "an integer")
    plist = field("partners", list, None, lambda v: len(v) >= 2, "a list of at least two partners")
    partners, seen = [], set()
    for i, p in enumerate(plist):
        where = f"{path}: partners[{i}]"
        if not isinstance(p, dict) or not isinstance(p.get("method"), str) or not _NAME.fullmatch(p["method"]):
            raise ConcordError(f"{where}: needs 'method' (a name of letters, digits and _ . + -)")
        if p["method"] in seen:
            raise ConcordError(f"{where}: method {p['method']!r} is listed twice")
        seen.add(p["method"])
        extra = set(p) - {"method", "run", "zoo", "id", "checkpoint"}
        if extra or (("run" in p) == ("zoo" in p)) or ("zoo" in p and "id" not in p):
            raise ConcordError(f"{where}: give either run: FOLDER (and optionally checkpoint: N) or zoo: FILE with "
                               "id: ZOO_ID")
        q = dict(p)
        for k in ("run", "zoo"):
            if k in q:
                q[k] = Path(q[k]) if Path(q[k]).is_absolute() else path.parent / q[k]
        partners.append(q)
    return StudySpec(path, name, layout, horizon, tick_rate, out, gpp, rating, partners, seed)


class Study:
    """The protocol's state, kept in the study folder (see the module docstring)."""

    def __init__(self, spec: StudySpec):
        self.spec = spec
        self.square = latin_square(len(spec.partners))
        self.lock = threading.Lock()
        folder = spec.folder
        self.participants: dict[str, int] = {}
        f = folder / "participants.json"
        if f.exists():
            try:
                self.participants = {str(k): int(v) for k, v in read_json(f, "participants file").items()}
            except (ValueError, AttributeError) as exc:
                raise ConcordError(f"{f}: damaged ({exc}); it maps participant ids to Latin-square rows") from None

    # ------------------------------------------------------------------ files
    def _answers_path(self, participant: str) -> Path:
        return self.spec.folder / "answers" / f"{participant}.json"

    def record(self, participant: str) -> dict:
        f = self._answers_path(participant)
        if f.exists():
            return read_json(f, "answers file")
        row = self.participants[participant]
        order = [self.spec.methods[i] for i in self.square[row % len(self.square)]]
        return {"participant": participant, "study": self.spec.name, "latin_square_row": row, "order": order,
                "games": [], "answers": []}

    def _save(self, participant: str, rec: dict) -> None:
        write_json(self._answers_path(participant), rec)

    def enrol(self, participant: str) -> None:
        with self.lock:
            if participant not in self.participants:
                self.participants[participant] = len(self.participants)
                write_json(self.spec.folder / "participants.json", self.participants)

    # ------------------------------------------------------------------ protocol
    def next_step(self, participant: str) -> dict:
        """What the participant does next: a game with a partner, a question, or nothing (done)."""
        self.enrol(participant)
        rec = self.record(participant)
        g = self.spec.games_per_partner
        n_games = len([x for x in rec["games"] if x.get("complete")])
        k = n_games // g  # the partner being played (0-based)
        letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
        # a question is due once every game with the second, third, ... partner is played
        due = [j for j in range(1, len(rec["order"])) if n_games >= (j + 1) * g]
        asked = {a["after_partner"] for a in rec["answers"]}
        for j in due:
            if j not in asked:
                return {"step": "question", "after_partner": j, "previous": f"Partner {letters[j - 1]}",
                        "current": f"Partner {letters[j]}", "rating": self.spec.rating}
        if k >= len(rec["order"]):
            return {"step": "done", "games": n_games}
        return {"step": "game", "partner": rec["order"][k], "label": f"Partner {letters[k]}",
                "game": n_games + 1, "of": g * len(rec["order"])}

    def game_played(self, participant: str, method: str, game_id: str, score: float, complete: bool,
                    path: str | None) -> None:
        with self.lock:
            rec = self.record(participant)
            rec["games"].append({"game": game_id, "method": method, "score": score, "complete": complete,
                                 "file": None if path is None else Path(path).name})
            self._save(participant, rec)

    def answer(self, participant: str, body: dict) -> dict:
        step = self.next_step(participant)
        if step["step"] != "question":
            raise ValueError("no question is due")
        pref = body.get("preferred")
        if pref not in ("previous", "current"):
            raise ValueError("preferred must be 'previous' or 'current'")
        rating = body.get("rating")
        if self.spec.rating and rating is not None and (not isinstance(rating, int) or isinstance(rating, bool)
                                                       or not 1 <= rating <= 5):
            raise ValueError("rating must be an integer from 1 to 5")
        with self.lock:
            rec = self.record(participant)
            j = step["after_partner"]
            a, b = rec["order"][j - 1], rec["order"][j]
            rec["answers"].append({"after_partner": j, "previous": a, "current": b,
                                   "preferred": a if pref == "previous" else b,
                                   "rating": rating if self.spec.rating else None, "rated": b})
            self._save(participant, rec)
        return self.next_step(participant)

    def describe(self) -> dict:
        return {"name": self.spec.name, "partners": len(self.spec.partners),
                "games_per_partner": self.spec.games_per_partner, "rating": self.spec.rating}
