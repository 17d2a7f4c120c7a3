"""The ``play serve`` web app (Starlette on uvicorn): a lobby, the game page, and a websocket per seat.

Routes:

* ``GET /``: the game page (static HTML + JS, no build step);
* ``GET /api/config``: the layout's grid, horizon, tick rate and the partners on offer;
* ``POST /api/join`` ``{"partner": ID, "participant": ID?}``: a seat in a new game with that partner
  (``human``: the oldest game waiting for a second person, or a new one), with its seat token and the
  participant's pseudonymous id (``p-`` and 12 hex digits, issued here; a browser sends it back in
  later joins so its games are grouped);
* ``WS /ws/{game}``: the seat's socket. Its first message must be ``{"token": ...}``; a wrong token
  closes the socket (code 4403) and is logged. Then ``{"action": "north"|"south"|"east"|"west"|"stay"|
  "interact"}`` messages set the seat's key for the next tick. Anything else (not JSON, other keys,
  longer than :data:`MAX_MESSAGE` bytes, binary) is dropped with a log line.
"""

from __future__ import annotations

import asyncio
import json
import logging
import re
import secrets
from pathlib import Path
from typing import Any

from concordctl.envs.overcooked import get_layout
from concordctl.envs.overcooked.engine import ACTION_NAMES
from concordctl.play.agents import Partner
from concordctl.play.game import Game, Seat

log = logging.getLogger("concordctl.play")

STATIC = Path(__file__).parent / "static"
MAX_MESSAGE = 256  # bytes of one client message the game reads; longer ones are dropped
WS_MAX_SIZE = 64 * 1024  # the websocket layer refuses frames above this (closing that socket)
TOKEN_TIMEOUT_S = 10.0
MAX_GAMES = 64  # games waiting or running at once; more joins are refused (503) until some end
_PARTICIPANT = re.compile(r"^p-[0-9a-f]{12}$")
HUMAN = Partner("human", "another person (the lobby pairs you)", "human")


class PlayServer:
    """The games of one server process."""

    def __init__(self, layout: str, horizon: int, tick_rate: float, partners: list[Partner], record_dir: Path,
                 study: str = "default", seed: int = 0, allow_human: bool = True, protocol=None):
        self.layout = get_layout(layout)
        self.horizon, self.tick_rate = int(horizon), float(tick_rate)
        self.partners = {p.id: p for p in partners}
        if allow_human:
            self.partners[HUMAN.id] = HUMAN
        self.record_dir, self.study, self.seed = Path(record_dir), study, int(seed)
        self.protocol = protocol  # a concordctl.play.study.Study: games in its order, then its questions
        self.study_partners: dict[str, Partner] = {}
        self.games: dict[str, Game] = {}
        self.finished: list[dict] = []
        self.memory: dict = {}  # per (participant, run): what Concord recognised in earlier games
        self.game_counts: dict[str, int] = {}
        self._n = 0
        self._count_recorded()

    def _count_recorded(self) -> None:
        """Game indices go on from the games already recorded in this study's folder."""
        folder = self.record_dir / self.study
        if not folder.is_dir():
            return
        from concordctl.teammates.store import Zoo

        for f in sorted(folder.glob("*.h5")):
            try:
                with Zoo(f) as z:
                    for i in z.trajectory_ids():
                        for p in z.trajectories(i).provenance.get("participants", []):
                            self.game_counts[p] = self.game_counts.get(p, 0) + 1
            except Exception as exc:  # a damaged file is the user's to look at; the server still starts
                log.warning("%s: not counted (%s)", f, exc)

    # ------------------------------------------------------------------ games
    def config(self) -> dict:
        lay = self.layout
        return {"layout": lay.name, "grid": list(lay.terrain), "width": lay.width, "height": lay.height,
                "horizon": self.horizon, "tick_rate": self.tick_rate,
                "partners": [p.describe() for p in self.partners.values()],
                "study": None if self.protocol is None else self.protocol.describe()}

    def _new_game(self, partner: Partner, seats: list[Seat], participant: str) -> Game:
        self._n += 1
        gid = secrets.token_hex(8)
        index = self.game_counts.get(participant, 0)
        self.game_counts[participant] = index + 1
        game = Game(gid, self.layout.name, self.horizon, self.tick_rate, partner, seats, self.study, index,
                    self.record_dir, self.seed + self._n)
        game.on_end = self._ended
        self.games[gid] = game

        def make_agent(seat: int):
            human = next((s.participant for s in seats if s.kind == "human"), "")
            return partner.make(seat, game.seed, human, self.memory)

        game.task = asyncio.get_running_loop().create_task(game.run(make_agent))
        return game

    def _ended(self, game: Game) -> None:
        if self.protocol is not None and game.partner.id.startswith("study:") and game.actions:
            human = next(s.participant for s in game.seats if s.kind == "human")
            self.protocol.game_played(human, game.partner.id[len("study:"):], game.id, game.score,
                                      game.end_reason == "horizon", None if game.record_path is None
                                      else str(game.record_path))
        self.finished.append({"game": game.id, "partner": game.partner.id, "steps": len(game.actions),
                              "score": game.score, "reason": game.end_reason,
                              "recorded": None if game.record_path is None else str(game.record_path),
                              "tick_late_max_s": max(game.lates) if game.lates else 0.0})
        del self.finished[:-1000]  # the last thousand games are enough for /api/stats
        self.games.pop(game.id, None)

    def join(self, body: Any) -> dict:
        if not isinstance(body, dict):
            raise ValueError("the body must be a JSON object")
        pid = body.get("partner")
        if not isinstance(pid, str) or pid not in self.partners:
            raise ValueError(f"unknown partner; allowed: {', '.join(self.partners)}")
        participant = body.get("participant")
        if not (isinstance(participant, str) and _PARTICIPANT.fullmatch(participant)):
            participant = "p-" + secrets.token_hex(6)
        partner = self.partners[pid]
        if len(self.games) >= MAX_GAMES and not (partner.kind == "human" and any(
                g.partner is HUMAN and g.status == "waiting" and g.open_human_seat() is not None
                for g in self.games.values())):
            raise OverflowError(f"the server runs {MAX_GAMES} games already; try again in a minute")
        if partner.kind == "study":  # the participant's next game in the study's order
            step = self.protocol.next_step(participant)
            if any(participant in (x.participant for x in g.seats) for g in self.games.values()):
                raise ValueError("this participant is in a game already (one game at a time in a study)")
            if step["step"] != "game":
                raise ValueError(f"no game is due in the study (next: {step['step']})")
            partner = self.study_partners[step["partner"]]
        if partner.kind == "human":
            for game in self.games.values():
                seat = game.open_human_seat()
                if (game.partner is HUMAN and game.status == "waiting" and seat is not None
                        and participant not in (s.participant for s in game.seats)):
                    game.seats[seat].participant = participant
                    return self._seat_reply(game, seat, participant)
            seats = [Seat("human", participant), Seat("human", "")]
            game = self._new_game(partner, seats, participant)
            return self._seat_reply(game, 0, participant)
        seats = [Seat("ai"), Seat("human", participant)]  # the AI in seat 0, where the learners play
        game = self._new_game(partner, seats, participant)
        return self._seat_reply(game, 1, participant)

    def _seat_reply(self, game: Game, seat: int, participant: str) -> dict:
        partner = game.partner.describe()
        if self.protocol is not None:  # participants never learn which method they play with
            partner = {"id": "study", "label": self.protocol.next_step(participant).get("label", ""), "kind": "ai"}
        return {"game": game.id, "seat": seat, "token": game.seats[seat].token, "participant": participant,
                "partner": partner, "game_index": game.game_index}

    def study_request(self, body: Any, answer: bool) -> dict:
        if self.protocol is None:
            raise ValueError("this server runs no study")
        if not isinstance(body, dict):
            raise ValueError("the body must be a JSON object")
        participant = body.get("participant")
        if not (isinstance(participant, str) and _PARTICIPANT.fullmatch(participant)):
            participant = "p-" + secrets.token_hex(6)
        step = self.protocol.answer(participant, body) if answer else self.protocol.next_step(participant)
        return {"participant": participant, **step}

    # ------------------------------------------------------------------ sockets
    async def socket(self, ws) -> None:
        await ws.accept()
        gid = ws.path_params.get("game", "")
        game = self.games.get(gid)
        try:
            first = await asyncio.wait_for(ws.receive_text(), TOKEN_TIMEOUT_S)
            token = json.loads(first).get("token", "") if len(first) <= MAX_MESSAGE else ""
        except Exception:
            token = ""
        seat = game.seat_of(token) if game is not None and isinstance(token, str) else None
        if seat is None or game.seats[seat].socket is not None:
            log.warning("refused a socket for game %s: %s", gid[:16],
                        "no such game" if game is None else "wrong seat token" if seat is None else "seat taken")
            try:
                await ws.close(code=4403)
            except Exception:  # the client went away first
                pass
            return
        s = game.seats[seat]
        s.socket = ws
        await ws.send_json({"type": "hello", "seat": seat, "game_index": game.game_index, **game.message("waiting")})
        if game.all_connected() and game.open_human_seat() is None:
            game.ready.set()
        try:
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                self._read(game, seat, msg)
        except Exception as exc:
            log.info("game %s seat %d: socket ended (%s)", game.id, seat, exc.__class__.__name__)
        finally:
            if game.status != "ended":
                game.left(seat)
            else:
                s.socket = None

    @staticmethod
    def _read(game: Game, seat: int, msg: dict) -> None:
        text = msg.get("text")
        if text is None:
            log.warning("game %s seat %d: dropped a binary message", game.id, seat)
            return
        if len(text.encode("utf-8", "replace")) > MAX_MESSAGE:
            log.warning("game %s seat %d: dropped a message of %d bytes (most %d)", game.id, seat, len(text),
                        MAX_MESSAGE)
            return
        try:
            data = json.loads(text)
            action = data["action"]
            index = ACTION_NAMES.index(action)
        except (ValueError, KeyError, TypeError):
            log.warning("game %s seat %d: dropped a malformed message %r", game.id, seat, text[:60])
            return
        game.key(seat, index)


def create_app(server: PlayServer):
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import FileResponse, JSONResponse
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles

    async def index(request: Request):
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def config(request: Request):
        return JSONResponse(server.config())

    async def join(request: Request):
        raw = await request.body()
        if len(raw) > 4096:
            return JSONResponse({"error": "request too large"}, status_code=413)
        try:
            reply = server.join(json.loads(raw or b"{}"))
        except (ValueError, TypeError) as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)
        except OverflowError as exc:
            return JSONResponse({"error": str(exc)}, status_code=503)
        return JSONResponse(reply)

    async def study(request: Request):
        raw = await request.body()
        if len(raw) > 4096:
            return JSONResponse({"error": "request too large"}, status_code=413)
        try:
            reply = server.study_request(json.loads(raw or b"{}"), request.url.path.endswith("/answer"))
        except (ValueError, TypeError) as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)
        return JSONResponse(reply)

    async def stats(request: Request):
        return JSONResponse({"running": len(server.games), "finished": server.finished})

    async def socket(ws):
        await server.socket(ws)

    routes = [Route("/", index), Route("/api/config", config), Route("/api/join", join, methods=["POST"]),
              Route("/api/stats", stats), Route("/api/study/next", study, methods=["POST"]),
              Route("/api/study/answer", study, methods=["POST"]), WebSocketRoute("/ws/{game}", socket),
              Mount("/static", StaticFiles(directory=STATIC), name="static")]
    return Starlette(routes=routes)


def serve(server: PlayServer, host: str, port: int) -> None:
    import uvicorn

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    app = create_app(server)
    # no access log: it would write each browser's address, which a study must not keep
    from uvicorn.config import WS_PROTOCOLS

    ws = "websockets-sansio" if "websockets-sansio" in WS_PROTOCOLS else "auto"
    uvicorn.run(app, host=host, port=port, ws_max_size=WS_MAX_SIZE, access_log=False, log_level="info", ws=ws)
