"""``concordctl play study``: the Latin square, a whole study played by a script and by headless
Chromium, stopped and resumed, and ``report --study`` drawing Fig. 5(a)/(b) from it."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
import urllib.request
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from concordctl.cli.main import app
from concordctl.errors import ConcordError
from concordctl.zoo.game_records import read_sets, replay_set
from concordctl.play.study import latin_square, load_study
from test_play import _browser, _free_port, _phase, _press, _wait

LAYOUT = "cramped_room"
METHODS = {"Feeder": "script-onion", "Server": "script-dish", "AllRound": "script-all"}


@pytest.mark.parametrize("m", [2, 3, 4, 5])
def test_the_latin_square_balances_positions_and_successions(m):
    rows = latin_square(m)
    assert all(sorted(r) == list(range(m)) for r in rows)
    for pos in range(m):  # every method equally often in every position
        assert len(set(Counter(r[pos] for r in rows).values())) == 1
    follows = Counter((r[k], r[k + 1]) for r in rows for k in range(m - 1))
    assert len(follows) == m * (m - 1) and len(set(follows.values())) == 1  # each ordered pair as often


def test_a_bad_study_file_names_the_field(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump({"name": "x", "partners": [{"method": "A", "run": "r"}], "tick_rate": 6}))
    with pytest.raises(ConcordError, match="'partners'.*at least two"):
        load_study(f)
    f.write_text(yaml.safe_dump({"name": "x", "partners": [{"method": "A", "run": "r"}, {"method": "B"}]}))
    with pytest.raises(ConcordError, match=r"partners\[1\]"):
        load_study(f)
    f.write_text(yaml.safe_dump({"name": "x", "colour": 1}))
    with pytest.raises(ConcordError, match="unknown field 'colour'"):
        load_study(f)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    from concordctl.teammates.policies import CategoricalPolicy, to_arrays
    from concordctl.teammates.store import PolicyRecord, ZooWriter

    root = tmp_path_factory.mktemp("study")
    with ZooWriter(root / "zoo.h5") as w:  # three fixed action distributions stand for three methods
        for k, name in enumerate(METHODS.values()):
            net = CategoricalPolicy(logits=np.roll([2.0, 1.0, 0.0, 0.0, 1.0, 1.0], k).tolist())
            w.put(PolicyRecord(id=f"{LAYOUT}/{name}", architecture=net.architecture(), encoding="lossless",
                               params=to_arrays(net), provenance={"kind": "scripted", "layout": LAYOUT}))
    spec = {"name": "pilot", "layout": LAYOUT, "horizon": 30, "tick_rate": 30, "out": "data",
            "games_per_partner": 1, "rating": True,
            "partners": [{"method": m, "zoo": "zoo.h5", "id": f"{LAYOUT}/{i}"} for m, i in METHODS.items()]}
    (root / "study.yaml").write_text(yaml.safe_dump(spec))
    return root


class _Server:
    def __init__(self, root: Path):
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(root / "server.log", "a")
        self.proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", "play", "study",
                                      str(root / "study.yaml"), "--port", str(self.port)],
                                     stdout=self.log, stderr=subprocess.STDOUT)
        for _ in range(1800):  # up to 3 min: a loaded machine starts python slowly
            try:
                urllib.request.urlopen(self.url + "/api/config", timeout=1)
                return
            except OSError:
                assert self.proc.poll() is None, (root / "server.log").read_text()
                time.sleep(0.1)

    def post(self, path: str, body: dict) -> dict:
        req = urllib.request.Request(self.url + path, data=json.dumps(body).encode(),
                                     headers={"Content-Type": "application/json"})
        return json.loads(urllib.request.urlopen(req).read())

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(10)
        self.log.close()


# a participant pressing random keys until the game ends: the load benchmark's player
from concordctl.play.bench import _game as _play  # noqa: E402


def test_a_study_by_script_and_by_browser_stops_resumes_and_reports(study):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    folder = study / "data" / "pilot"
    srv = _Server(study)
    try:
        # participant 1, by script: the first game and the first answer, then the server stops
        step = srv.post("/api/study/next", {})
        pid = step["participant"]
        assert step["step"] == "game" and step["label"] == "Partner A" and step["of"] == 3
        order = [step["partner"]]
        seat = srv.post("/api/join", {"partner": "study", "participant": pid})
        assert seat["partner"]["label"] == "Partner A" and "Feeder" not in json.dumps(seat)
        assert asyncio.run(_play(srv.port, seat, 0))["complete"]
        step = srv.post("/api/study/next", {"participant": pid})
        assert step["step"] == "game" and step["label"] == "Partner B"
        order.append(step["partner"])
        seat = srv.post("/api/join", {"partner": "study", "participant": pid})
        assert asyncio.run(_play(srv.port, seat, 1))["complete"]
        step = srv.post("/api/study/next", {"participant": pid})
        assert step["step"] == "question" and (step["previous"], step["current"]) == ("Partner A", "Partner B")
        step = srv.post("/api/study/answer", {"participant": pid, "preferred": "current", "rating": 4})
        assert step["step"] == "game" and step["label"] == "Partner C"
    finally:
        srv.stop()
    srv = _Server(study)  # resumed: participant 1 goes on with the third partner
    try:
        step = srv.post("/api/study/next", {"participant": pid})
        assert step["step"] == "game" and step["label"] == "Partner C" and step["game"] == 3
        seat = srv.post("/api/join", {"partner": "study", "participant": pid})
        assert asyncio.run(_play(srv.port, seat, 2))["complete"]
        step = srv.post("/api/study/answer", {"participant": pid, "preferred": "previous", "rating": 2})
        assert step["step"] == "done"

        # participant 2, in the browser, through the whole protocol
        d = _browser()
        try:
            d.get(srv.url + "/")
            _wait(lambda: d.find_element(By.ID, "study-go").is_displayed(), what="the study page")
            steps, games = [], 0

            def next_step(click) -> str:
                d.execute_script("document.body.dataset.study = ''")
                click()
                return _wait(lambda: d.execute_script("return document.body.dataset.study"), what="the next step")

            st = next_step(d.find_element(By.ID, "study-go").click)  # Start
            while st != "done":
                steps.append(st)
                if st == "question":
                    d.find_element(By.CSS_SELECTOR, 'input[name="preferred"][value="previous"]').click()
                    d.find_element(By.CSS_SELECTOR, 'input[name="rating"][value="5"]').click()
                    st = next_step(d.find_element(By.ID, "study-go").click)  # Next
                    continue
                d.find_element(By.ID, "study-go").click()  # Play
                _wait(lambda: _phase(d) == "running", what="the game")
                while _phase(d) == "running":
                    _press(d, Keys.ARROW_LEFT if games % 2 else Keys.ARROW_UP)
                _wait(lambda: _phase(d) == "ended", what="the end of the game")
                games += 1
                st = next_step(d.find_element(By.ID, "again").click)  # Continue
            assert steps == ["game", "game", "question", "game", "question"]
            assert "complete" in d.find_element(By.ID, "study-text").text
        finally:
            d.quit()
    finally:
        srv.stop()
    participants = json.loads((folder / "participants.json").read_text())
    assert len(participants) == 2 and sorted(participants.values()) == [0, 1]
    recs = {p: json.loads((folder / "answers" / f"{p}.json").read_text()) for p in participants}
    assert recs[pid]["order"][:2] == order and recs[pid]["order"] != next(r for p, r in recs.items() if p != pid)["order"]
    assert all(len(r["games"]) == 3 and len(r["answers"]) == 2 for r in recs.values())
    assert recs[pid]["answers"][0]["preferred"] == order[1] and recs[pid]["answers"][0]["rating"] == 4
    sets = read_sets([folder])
    assert len(sets) == 6 and all(replay_set(s)["first_mismatch"] is None for s in sets)
    assert {s.provenance["partner"] for s in sets} == {f"study:{m}" for m in METHODS}
    r = CliRunner().invoke(app, ["report", "--study", str(folder), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["participants"] == 2 and s["games"] == 6 and s["answers"] == 4
    assert all(s["returns"][m]["participants"] == 2 and s["returns"][m]["games"] == 2 for m in METHODS)
    d = np.array([[np.nan if v is None else v for v in row] for row in s["preference_difference"]])
    assert np.allclose(d, -d.T, equal_nan=True) and np.nansum(np.abs(d)) > 0
    assert np.array(s["comparisons"]).sum() == 2 * 4
    for f in ("fig5a_return.png", "fig5b_preference.png", "study.md"):
        assert (folder / "report" / f).stat().st_size > 0
