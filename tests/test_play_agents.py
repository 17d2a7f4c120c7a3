"""The AI seat of a browser game played by trained runs (no browser): Concord recognises a participant
from their earlier games, Oracle and Vanilla act as in `eval matrix`; a game with a run is recorded
and replays exactly. The games run the server's own :class:`Game` loop with stand-in sockets."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from typer.testing import CliRunner

from concordctl.cli.main import app
from concordctl.errors import ConcordError
from concordctl.play.agents import RunAgent, load_run_partner
from concordctl.play.game import Game, Seat
from concordctl.zoo.game_records import read_sets, replay_set
from concordctl.teammates.store import ZooWriter

from conftest import TINY_LEARNER  # noqa: E402  (the learners' settings for tiny test runs)
HORIZON = 20


from conftest import fixed_policy as _policy  # noqa: E402


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("play-runs")
    with ZooWriter(d / "zoo.h5") as w:
        w.put(_policy("mover", [2.0, 2.0, 2.0, 2.0, -2.0, 0.0]))
        w.put(_policy("sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0]))
    spec = {"name": "tiny", "env": {"family": "overcooked", "layout": "cramped_room", "horizon": HORIZON},
            "zoo": str(d / "zoo.h5"), "teammates": ["cramped_room/mover/final", "cramped_room/sitter/final"],
            "steps_per_teammate": 160, "eval": {"test_episodes": 2, "recognition_episodes": 2},
            "learner": TINY_LEARNER}
    (d / "tiny.yaml").write_text(yaml.safe_dump(spec))
    out = {}
    for algo in ("concord", "oracle", "vanilla"):
        out[algo] = d / algo
        r = CliRunner().invoke(app, ["train", "--stream", str(d / "tiny.yaml"), "--algo", algo, "--out",
                                     str(out[algo]), "--quiet"])
        assert r.exit_code == 0, r.output
    return out


class _Socket:
    """Stands in for a browser's websocket: keeps what the game sends, and presses keys on the states."""

    def __init__(self, game: Game, seat: int, keys):
        self.game, self.seat, self.keys, self.sent = game, seat, keys, []

    async def send_json(self, msg: dict) -> None:
        self.sent.append(msg)
        if msg["type"] in ("start", "state"):
            self.game.key(self.seat, next(self.keys))


def _play(partner, out: Path, participant: str, memory: dict, seed: int, index: int) -> Game:
    async def go() -> Game:
        seats = [Seat("ai"), Seat("human", participant)]
        game = Game(f"g{index}", "cramped_room", HORIZON, 200.0, partner, seats, "t", index, out, seed)
        rng = np.random.default_rng(seed)
        seats[1].socket = _Socket(game, 1, iter(lambda: int(rng.integers(6)), None))
        game.ready.set()
        await game.run(lambda seat: partner.make(seat, seed, participant, memory))
        return game

    return asyncio.run(go())


def test_concord_recognises_a_participant_from_their_earlier_games(runs, tmp_path):
    partner = load_run_partner(runs["concord"], "cramped_room", HORIZON)
    memory: dict = {}
    z_used = []
    for k in range(3):
        game = _play(partner, tmp_path, "p-000000000001", memory, seed=k, index=k)
        assert game.end_reason == "horizon" and game.record_path is not None
        z_used.append(game.extra)
    preds = memory[("p-000000000001", str(runs["concord"]))]["preds"]
    assert len(preds) == 3 and z_used[2]["recognised_from_games"] == 2
    # game 1 plays the prior (the mean learned embedding); later games the mean of the predictions so far
    agent = partner.make(0, 0, "p-000000000001", memory)
    want = torch.stack(preds).mean(0)
    fresh = partner.make(0, 0, "p-00000000000f", memory)
    assert not torch.allclose(agent.params["fc1.weight"], fresh.params["fc1.weight"])
    assert torch.allclose(agent.params["fc1.weight"], agent.m.learner.params_for(want)["fc1.weight"])
    (ts,) = [s for s in read_sets([tmp_path]) if s.id.endswith("/g2")]
    assert ts.provenance["partner"] == partner.id and ts.provenance["partner_recognition"]["prediction"]
    assert replay_set(ts)["first_mismatch"] is None


def test_oracle_and_vanilla_checkpoints_play_and_replay(runs, tmp_path):
    for algo in ("oracle", "vanilla"):
        partner = load_run_partner(runs[algo], "cramped_room", HORIZON)
        game = _play(partner, tmp_path / algo, "p-000000000002", {}, seed=3, index=0)
        assert game.end_reason == "horizon"
        (ts,) = read_sets([tmp_path / algo])
        acts = ts.arrays["actions"]
        assert acts.shape == (HORIZON, 2) and ts.provenance["seats"][0] == {"kind": "ai", "partner": partner.id}
        assert replay_set(ts)["states_matched"] == HORIZON


def test_a_run_on_another_layout_is_refused(runs):
    with pytest.raises(ConcordError, match="the run plays 'cramped_room'"):
        load_run_partner(runs["vanilla"], "coordination_ring", HORIZON)
    r = CliRunner().invoke(app, ["play", "serve", "--run", str(runs["vanilla"]), "--layout", "coordination_ring"])
    assert isinstance(r.exception, ConcordError) and "coordination_ring" in str(r.exception)


def test_a_tampered_recording_does_not_replay(runs, tmp_path):
    partner = load_run_partner(runs["vanilla"], "cramped_room", HORIZON)
    _play(partner, tmp_path, "p-000000000003", {}, seed=5, index=0)
    (ts,) = read_sets([tmp_path])
    acts = ts.arrays["actions"].copy()
    # change one human action to another move; the first change that alters the game must be found
    for t in range(HORIZON):
        for a in range(4):
            if a != acts[t, 1]:
                ts.arrays["actions"] = acts.copy()
                ts.arrays["actions"][t, 1] = a
                if replay_set(ts)["first_mismatch"] is not None:
                    assert replay_set(ts)["first_mismatch"].startswith(f"step {t}:")
                    return
    raise AssertionError("no action change was detected by the replay")


def _play_humans(out: Path, people: tuple[str, str], seed: int, index: int) -> Game:
    from concordctl.play.server import HUMAN

    async def go() -> Game:
        seats = [Seat("human", people[0]), Seat("human", people[1])]
        game = Game(f"h{index}", "cramped_room", HORIZON, 200.0, HUMAN, seats, "t", index, out, seed)
        for i in (0, 1):
            rng = np.random.default_rng(seed * 2 + i)
            seats[i].socket = _Socket(game, i, iter(lambda rng=rng: int(rng.integers(6)), None))
        game.ready.set()
        await game.run(lambda seat: None)
        return game

    return asyncio.run(go())


def test_zoo_build_bc_from_recorded_games_and_a_stream_takes_the_proxies(runs, tmp_path):
    from concordctl.runs.run import load_team
    from concordctl.zoo.game_proxies import play_samples
    from concordctl.streams import load_stream

    games = tmp_path / "games"
    vanilla = load_run_partner(runs["vanilla"], "cramped_room", HORIZON)
    _play(vanilla, games, "p-00000000000a", {}, seed=1, index=0)
    _play_humans(games, ("p-00000000000a", "p-00000000000b"), seed=2, index=1)
    _play_humans(games, ("p-00000000000b", "p-00000000000c"), seed=3, index=2)
    sets = read_sets([games])
    data = play_samples(sets, "cramped_room")
    # the AI seat of the first game is not cloned: 1 + 2 + 2 human seats of HORIZON steps
    assert len(data["actions"]) == 5 * HORIZON
    assert (data["participant"] == "p-00000000000a").sum() == 2 * HORIZON
    zoo = tmp_path / "zoo.h5"
    for group in ("participant", "pair"):
        r = CliRunner().invoke(app, ["zoo", "build", "--layout", "cramped_room", "--bc-from", str(games),
                                     "--bc-group", group, "--out", str(zoo)])
        assert r.exit_code == 0, r.output
    from concordctl.teammates.store import Zoo

    with Zoo(zoo) as z:
        ids = z.ids()
        prov = z.summary("cramped_room/bc-p-00000000000a/final")["provenance"]
    assert {"cramped_room/bc-p-00000000000a/final", "cramped_room/bc-p-00000000000b/final",
            "cramped_room/bc-p-00000000000c/final", "cramped_room/bc-play-pooled/final",
            "cramped_room/bc-p-00000000000a+p-00000000000b/final",
            "cramped_room/bc-p-00000000000b+p-00000000000c/final"} <= set(ids)
    assert prov["kind"] == "bc" and prov["data"]["samples"] == 2 * HORIZON and prov["data"]["seats"] == "human"
    spec = {"name": "people", "env": {"family": "overcooked", "layout": "cramped_room", "horizon": HORIZON},
            "zoo": str(zoo), "teammates": ["cramped_room/bc-p-00000000000a/final",
                                           "cramped_room/bc-p-00000000000b+p-00000000000c/final"],
            "steps_per_teammate": 80}
    (tmp_path / "people.yaml").write_text(yaml.safe_dump(spec))
    stream = load_stream(str(tmp_path / "people.yaml"))
    assert len(load_team(stream)) == 2
    r = CliRunner().invoke(app, ["zoo", "build", "--layout", "cramped_room", "--bc-from", str(games),
                                 "--bc-group", "family", "--out", str(zoo)])
    assert isinstance(r.exception, ConcordError) and "participant, pair" in str(r.exception)


@pytest.mark.parametrize("args, words", [
    (["play", "serve", "--tick-rate", "0"], "--tick-rate"),
    (["play", "serve", "--partner", "cramped_room/script-all/final"], "--zoo"),
    (["play", "serve", "--study", "a/b"], "--study"),
    (["play", "study", "no-such-study.yaml"], "no-such-study.yaml"),
    (["report"], "--study"),
])
def test_bad_play_input_is_one_error_line_and_exit_code_2(args, words, monkeypatch, capsys):
    import sys

    from concordctl.cli.main import main

    monkeypatch.setattr(sys, "argv", ["concordctl", *args])
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and words in err[0]


def test_a_game_nobody_connects_to_is_dropped_unrecorded(tmp_path):
    from concordctl.play.server import HUMAN

    async def go() -> Game:
        game = Game("idle", "cramped_room", HORIZON, 50.0, HUMAN, [Seat("human", "p-000000000009"), Seat("human")],
                    "t", 0, tmp_path, 0)
        game.join_timeout_s = 0.05
        await game.run(lambda seat: None)
        return game

    game = asyncio.run(go())
    assert game.status == "ended" and game.end_reason == "nobody connected in time"
    assert game.record_path is None and not list(tmp_path.rglob("*.h5"))


def test_the_server_refuses_joins_beyond_its_game_limit(tmp_path, monkeypatch):
    from concordctl.play import server as srv
    from concordctl.play.agents import Partner

    monkeypatch.setattr(srv, "MAX_GAMES", 3)

    async def go():
        s = srv.PlayServer("cramped_room", HORIZON, 6.0, [Partner("zoo:x", "x", "zoo", lambda *a: None)], tmp_path)
        replies = [s.join({"partner": "zoo:x"}) for _ in range(3)]
        with pytest.raises(OverflowError):
            s.join({"partner": "zoo:x"})
        with pytest.raises(ValueError, match="unknown partner"):
            s.join({"partner": "zoo:y"})
        for g in list(s.games.values()):
            g.task.cancel()
        return replies

    replies = asyncio.run(go())
    assert len({r["token"] for r in replies}) == 3 and all(r["seat"] == 1 for r in replies)
