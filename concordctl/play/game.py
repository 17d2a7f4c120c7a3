"""One browser game: the engine stepped at a fixed tick rate, seats, inputs, and its recording.

The server owns the game: every tick it takes each human seat's last key (STAY when none came since
the previous tick) and the AI seat's action, steps the engine once, and sends the new state to every
seat's browser. The browsers only draw and send keys.
"""

from __future__ import annotations

import asyncio
import datetime as _dt
import logging
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.envs.overcooked.engine import ACTION_NAMES

log = logging.getLogger("concordctl.play")

STAY = ACTION_NAMES.index("stay")


@dataclass
class Seat:
    kind: str  # "human" or "ai"
    participant: str = ""
    token: str = field(default_factory=lambda: secrets.token_urlsafe(24))
    socket: Any = None
    pending: int = STAY
    agent: Any = None

    def describe(self, partner: str) -> dict:
        if self.kind == "human":
            return {"kind": "human", "participant": self.participant}
        return {"kind": "ai", "partner": partner}


class Game:
    def __init__(self, gid: str, layout: str, horizon: int, tick_rate: float, partner, seats: list[Seat],
                 study: str, game_index: int, record_dir: Path, seed: int):
        self.id, self.layout, self.horizon, self.tick_rate = gid, layout, int(horizon), float(tick_rate)
        self.partner, self.seats, self.study, self.game_index = partner, seats, study, int(game_index)
        self.record_dir, self.seed = Path(record_dir), int(seed)
        self.env = OvercookedVecEnv(layout, num_envs=1, horizon=self.horizon, seed=seed, obs=None, auto_reset=False)
        self.state = self.env.get_state_dicts()[0]
        self.states: list[dict] = []
        self.actions: list[list[int]] = []
        self.rewards: list[float] = []
        self.times: list[float] = []
        self.score = 0.0
        self.status = "waiting"  # waiting -> running -> ended
        self.end_reason = ""
        self.ready = asyncio.Event()
        self.lates: list[float] = []
        self.record_path: Path | None = None
        self.extra: dict = {}
        self.task: asyncio.Task | None = None
        self.on_end = None  # callback(game)
        # how long the seats may take to connect (a person waiting in the lobby for another: longer)
        self.join_timeout_s = 600.0 if sum(x.kind == "human" for x in seats) == 2 else 60.0

    # ------------------------------------------------------------------ seats
    def seat_of(self, token: str) -> int | None:
        for i, s in enumerate(self.seats):
            if s.kind == "human" and secrets.compare_digest(s.token.encode(), str(token).encode()):
                return i
        return None

    def all_connected(self) -> bool:
        return all(s.socket is not None for s in self.seats if s.kind == "human")

    def open_human_seat(self) -> int | None:
        for i, s in enumerate(self.seats):
            if s.kind == "human" and not s.participant:
                return i
        return None

    def key(self, seat: int, action: int) -> None:
        if self.status == "running":
            self.seats[seat].pending = int(action)

    def left(self, seat: int) -> None:
        """A seat's browser went away: the game ends (kept as incomplete if it had started)."""
        self.seats[seat].socket = None
        if self.status == "running":
            self.end_reason = f"seat {seat} left"
            self.status = "stopping"
        elif self.status == "waiting":
            self.end_reason = f"seat {seat} left before the start"
            self.status = "ended"
            self.ready.set()

    # ------------------------------------------------------------------ messages
    def time_left(self) -> int:
        return self.horizon - int(self.state["timestep"])

    def message(self, kind: str) -> dict:
        return {"type": kind, "state": self.state, "score": self.score, "time_left": self.time_left(),
                "horizon": self.horizon}

    async def send_all(self, msg: dict) -> None:
        for i, s in enumerate(self.seats):
            if s.socket is not None:
                try:
                    await s.socket.send_json(msg)
                except Exception:  # a socket closing under us: its handler ends the game
                    pass

    # ------------------------------------------------------------------ the loop
    async def run(self, make_agent) -> None:
        try:
            await self._run(make_agent)
        except Exception:  # never let one game take the server down
            log.exception("game %s failed", self.id)
            self.end_reason = self.end_reason or "server error"
            if self.status != "ended":
                self.status = "stopping"
            await self._finish()

    async def _run(self, make_agent) -> None:
        try:
            await asyncio.wait_for(self.ready.wait(), self.join_timeout_s)
        except asyncio.TimeoutError:  # a seat nobody took: the game is dropped (nothing was played)
            self.end_reason, self.status = "nobody connected in time", "ended"
        if self.status == "ended":
            await self._finish(record=False)
            return
        for i, s in enumerate(self.seats):
            if s.kind == "ai":
                s.agent = make_agent(i)
        loop = asyncio.get_running_loop()
        period = 1.0 / self.tick_rate
        self.status = "running"
        self.started_utc = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        await self.send_all(self.message("start"))
        t0 = loop.time()
        due = t0
        for step in range(self.horizon):
            due += period
            await asyncio.sleep(max(0.0, due - loop.time()))
            late = max(0.0, loop.time() - due)
            self.lates.append(late)
            if late > period:  # a tick missed: go on from now rather than rushing through the missed ones
                due = loop.time()
            if self.status != "running":
                break
            joint = [STAY, STAY]
            for i, s in enumerate(self.seats):
                if s.kind == "human":
                    joint[i], s.pending = s.pending, STAY
                else:
                    joint[i] = s.agent.act(self.env)
            self.states.append(self.state)
            self.actions.append(joint)
            self.times.append(loop.time() - t0)
            _, r, _, _ = self.env.step(np.asarray([joint], dtype=np.int64))
            for i, s in enumerate(self.seats):
                if s.kind == "ai":
                    s.agent.observe(joint[1 - i])
            self.rewards.append(float(r[0]))
            self.score += float(r[0])
            self.state = self.env.get_state_dicts()[0]
            if step < self.horizon - 1:
                await self.send_all(self.message("state"))
        if self.status == "running":
            self.end_reason = "horizon"
        await self._finish()

    async def _finish(self, record: bool = True) -> None:
        complete = self.end_reason == "horizon"
        self.status = "ended"
        for s in self.seats:
            if s.agent is not None:
                try:
                    self.extra = s.agent.finish() or {}
                except Exception:
                    log.exception("game %s: the AI seat's end-of-game step failed", self.id)
        if record and self.actions:
            self.record_path = await asyncio.to_thread(self._write, complete)
        msg = self.message("end")
        msg.update(complete=complete, reason=self.end_reason,
                   recorded=None if self.record_path is None else self.record_path.name)
        await self.send_all(msg)
        if self.on_end is not None:
            self.on_end(self)

    def _write(self, complete: bool) -> Path:
        from concordctl.zoo.game_records import build_set, write_game

        lates = np.asarray(self.lates or [0.0])
        ts = build_set(set_id=f"play/{self.study}/{self.layout}/{self.id}", layout=self.layout, horizon=self.horizon,
                       tick_rate=self.tick_rate, states=self.states, final_state=self.state, actions=self.actions,
                       rewards=self.rewards, times=self.times,
                       seats=[s.describe(self.partner.id) for s in self.seats], partner=self.partner.id,
                       study=self.study, game_index=self.game_index, complete=complete,
                       started_utc=getattr(self, "started_utc", ""), end_reason=self.end_reason)
        ts.provenance["tick_late_s"] = {"max": float(lates.max()), "mean": float(lates.mean())}
        if self.extra:
            ts.provenance["partner_recognition"] = self.extra
        path = self.record_dir / self.study / f"{self.id}.h5"
        t = time.perf_counter()
        write_game(path, ts)
        log.info("game %s recorded: %s (%d steps, score %g, %s, %.0f ms)", self.id, path, len(self.actions),
                 self.score, "complete" if complete else "incomplete", 1000 * (time.perf_counter() - t))
        return path
