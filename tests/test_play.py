"""``concordctl play serve`` with real browsers: headless Chromium driven by Selenium plays against a
scripted zoo policy and against another browser; the recordings replay exactly in the engine.

Needs Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs them) and the ``play``
extra (starlette, uvicorn, websockets, selenium).
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from concordctl.zoo.game_records import read_sets, replay_set

LAYOUT = "cramped_room"
HORIZON = 40
TICK_RATE = 10
PARTNER = f"zoo:{LAYOUT}/script-all"
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
NORTH, SOUTH, EAST, WEST, STAY, INTERACT = range(6)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from concordctl.teammates.scripted import scripted_records
    from concordctl.teammates.store import ZooWriter

    root = tmp_path_factory.mktemp("play")
    zoo = root / "zoo.h5"
    with ZooWriter(zoo) as w:
        for rec in scripted_records(LAYOUT, roles=("all",), episodes=1):
            w.put(rec)
    port = _free_port()
    out = root / "games"
    log = open(root / "server.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", "play", "serve", "--layout", LAYOUT,
                             "--zoo", str(zoo), "--port", str(port), "--horizon", str(HORIZON), "--tick-rate",
                             str(TICK_RATE), "--out", str(out), "--study", "test"],
                            stdout=log, stderr=subprocess.STDOUT, env={**os.environ})
    url = f"http://127.0.0.1:{port}"
    for _ in range(1800):  # up to 3 min: a loaded machine starts python slowly
        try:
            urllib.request.urlopen(url + "/api/config", timeout=1)
            break
        except OSError:
            if proc.poll() is not None:
                raise RuntimeError((root / "server.log").read_text())
            time.sleep(0.1)
    yield {"url": url, "port": port, "out": out / "test", "log": root / "server.log", "proc": proc}
    proc.terminate()
    proc.wait(10)
    log.close()


def _browser():
    from concordctl.play.keys2019 import chromium

    return chromium(CHROMIUM, CHROMEDRIVER, (900, 700))


def _phase(driver) -> str:
    return driver.execute_script("return document.body.dataset.phase || ''")


def _wait(cond, timeout=30.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _press(driver, key) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(driver).send_keys(key).perform()


def _record_of(server, game_id: str):
    path = server["out"] / f"{game_id}.h5"
    _wait(path.exists, 10, f"the recording {path}")
    (ts,) = read_sets([path])
    return ts


def _join(server, partner: str) -> dict:
    req = urllib.request.Request(server["url"] + "/api/join", data=json.dumps({"partner": partner}).encode(),
                                 headers={"Content-Type": "application/json"})
    return json.loads(urllib.request.urlopen(req).read())


def test_a_browser_plays_a_whole_game_with_a_zoo_policy_and_it_replays_exactly(server):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    d = _browser()
    try:
        d.get(server["url"] + "/")
        _wait(lambda: d.find_elements(By.CSS_SELECTOR, f'button.partner[data-id="{PARTNER}"]'), what="the lobby")
        d.find_element(By.CSS_SELECTOR, f'button.partner[data-id="{PARTNER}"]').click()
        _wait(lambda: _phase(d) in ("running", "ended"), what="the game to start")
        keys = [Keys.ARROW_UP, Keys.ARROW_LEFT, Keys.SPACE, Keys.ARROW_DOWN, Keys.ARROW_RIGHT, Keys.SPACE]
        k = 0
        while _phase(d) == "running":
            _press(d, keys[k % len(keys)])
            k += 1
            time.sleep(0.03)
        _wait(lambda: _phase(d) == "ended", what="the end of the game")
        shown = d.find_element(By.ID, "final-score").text
        assert d.find_element(By.ID, "final").is_displayed()
        game_id = d.execute_script("return document.body.dataset.game")
    finally:
        d.quit()
    ts = _record_of(server, game_id)
    prov = ts.provenance
    assert prov["complete"] and prov["partner"] == PARTNER and prov["layout"] == LAYOUT
    assert ts.arrays["actions"].shape == (HORIZON, 2)
    assert float(shown) == prov["score"] == float(ts.arrays["rewards"].sum())
    # the keys pressed in the page moved the human's chef (seat 1); the AI sits in seat 0
    human = set(ts.arrays["actions"][:, 1].tolist())
    assert human - {STAY}, "no key press reached the game"
    assert [s["kind"] for s in prov["seats"]] == ["ai", "human"]
    assert prov["participant"].startswith("p-") and len(prov["participant"]) == 14
    assert np.all(np.diff(ts.arrays["time"]) > 0)
    r = replay_set(ts)
    assert r["first_mismatch"] is None and r["states_matched"] == r["rewards_matched"] == HORIZON


def test_two_browsers_play_through_the_lobby_and_a_stolen_game_id_moves_no_chef(server):
    import websockets
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    a, b, thief = _browser(), _browser(), _browser()
    try:
        for d in (a, b, thief):
            d.get(server["url"] + "/")
        for d in (a, b):
            _wait(lambda d=d: d.find_elements(By.CSS_SELECTOR, 'button.partner[data-id="human"]'), what="the lobby")
            d.find_element(By.CSS_SELECTOR, 'button.partner[data-id="human"]').click()
        for d in (a, b):
            _wait(lambda d=d: _phase(d) == "running", what="the lobby to pair the two browsers")
        gid = a.execute_script("return document.body.dataset.game")
        assert gid and b.execute_script("return document.body.dataset.game") == gid
        # the thief's page knows the game id but not a seat token
        _wait(lambda: thief.execute_script("return typeof play === 'function'"), what="the thief's page")
        thief.execute_script("play(arguments[0], 'guessed-token', 0, null)", gid)
        _wait(lambda: _phase(thief) == "closed", what="the server to refuse the thief's page")
        assert "not yours" in thief.find_element(By.ID, "status").text

        async def raw_thief() -> list:
            codes = []
            for first in ({"token": "guess"}, {"action": "south"}, {"token": ""}):
                async with websockets.connect(f"ws://127.0.0.1:{server['port']}/ws/{gid}") as ws:
                    await ws.send(json.dumps(first))
                    await ws.send(json.dumps({"action": "south"}))
                    try:
                        while True:
                            await ws.recv()
                    except websockets.ConnectionClosed as exc:
                        codes.append(exc.rcvd.code if exc.rcvd else None)
            return codes

        assert asyncio.run(raw_thief()) == [4403, 4403, 4403]
        # seat 0 only ever presses left, seat 1 only up; the thief presses down and space
        while _phase(a) == "running" or _phase(b) == "running":
            _press(a, Keys.ARROW_LEFT)
            _press(b, Keys.ARROW_UP)
            _press(thief, Keys.ARROW_DOWN)
            _press(thief, Keys.SPACE)
        for d in (a, b):
            _wait(lambda d=d: _phase(d) == "ended", what="the end of the game")
        assert a.find_element(By.ID, "final-score").text == b.find_element(By.ID, "final-score").text
    finally:
        for d in (a, b, thief):
            d.quit()
    ts = _record_of(server, gid)
    prov = ts.provenance
    assert prov["partner"] == "human" and prov["complete"]
    assert [s["kind"] for s in prov["seats"]] == ["human", "human"]
    assert len(set(prov["participants"])) == 2
    acts = ts.arrays["actions"]
    assert set(acts[:, 0].tolist()) <= {WEST, STAY} and WEST in acts[:, 0]
    assert set(acts[:, 1].tolist()) <= {NORTH, STAY} and NORTH in acts[:, 1]
    assert replay_set(ts)["first_mismatch"] is None
    assert "wrong seat token" in server["log"].read_text()


def test_a_closed_tab_ends_the_game_and_keeps_it_marked_incomplete(server):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    d = _browser()
    try:
        d.get(server["url"] + "/")
        _wait(lambda: d.find_elements(By.CSS_SELECTOR, f'button.partner[data-id="{PARTNER}"]'), what="the lobby")
        d.find_element(By.CSS_SELECTOR, f'button.partner[data-id="{PARTNER}"]').click()
        _wait(lambda: _phase(d) == "running", what="the game to start")
        game_id = d.execute_script("return document.body.dataset.game")
        for _ in range(5):
            _press(d, Keys.ARROW_UP)
            time.sleep(0.1)
    finally:
        d.quit()  # the tab goes away mid-game
    ts = _record_of(server, game_id)
    prov = ts.provenance
    assert not prov["complete"] and prov["end_reason"] == "seat 1 left"
    assert 0 < ts.arrays["actions"].shape[0] < HORIZON
    assert replay_set(ts)["first_mismatch"] is None


async def _client(port: int, gid: str, token: str, rng: np.random.Generator, junk: bool = False) -> dict:
    import websockets

    names = ["north", "south", "east", "west", "stay", "interact"]
    async with websockets.connect(f"ws://127.0.0.1:{port}/ws/{gid}") as ws:
        await ws.send(json.dumps({"token": token}))
        async for raw in ws:
            msg = json.loads(raw)
            if msg["type"] == "end":
                return msg
            if junk:  # malformed, oversized and binary messages, then a good one
                await ws.send("{not json")
                await ws.send(json.dumps({"action": "fly"}))
                await ws.send(json.dumps({"action": "north", "pad": "x" * 5000}))
                await ws.send(b"\x00" * 100)
            await ws.send(json.dumps({"action": names[int(rng.integers(6))]}))
    raise AssertionError("the socket closed before the game ended")


def test_malformed_messages_are_dropped_and_the_game_goes_on(server):
    seat = _join(server, PARTNER)
    end = asyncio.run(_client(server["port"], seat["game"], seat["token"], np.random.default_rng(0), junk=True))
    assert end["complete"]
    ts = _record_of(server, seat["game"])
    assert ts.provenance["complete"] and ts.arrays["actions"].shape == (HORIZON, 2)
    text = server["log"].read_text()
    assert "dropped a malformed message" in text and "dropped a binary message" in text
    assert "dropped a message of" in text


def test_eight_games_at_once_all_finish_and_are_recorded(server):
    seats = [_join(server, PARTNER) for _ in range(8)]

    async def all_games():
        return await asyncio.gather(*(_client(server["port"], s["game"], s["token"], np.random.default_rng(i))
                                      for i, s in enumerate(seats)))

    ends = asyncio.run(all_games())
    assert all(e["complete"] for e in ends)
    late = []
    for s in seats:
        ts = _record_of(server, s["game"])
        assert ts.provenance["complete"] and ts.arrays["actions"].shape == (HORIZON, 2)
        late.append(ts.provenance["tick_late_s"]["max"])
    print(f"8 games at {TICK_RATE} steps/s: worst tick delay {max(late) * 1000:.1f} ms "
          f"(mean of the games' worst {np.mean(late) * 1000:.1f} ms)")
