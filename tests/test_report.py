"""``concordctl report`` on tiny synthetic run folders written here (docs/run-format.md)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from concordctl.errors import ConcordError
from concordctl.report import build_report

TEAMMATES = ["toy/mep-0/final", "toy/mep-1/final", "toy/hsp-0/final"]
SEEDS = (0, 1, 2)


def concord_P(s: int) -> list:
    # average 100 + s; forgetting 0; forward transfer (80 + 80) / 2 = 80
    return [[100 + s, 100 + s, 100 + s], [80, 100 + s, 100 + s], [70, 80, 100 + s]]


def vanilla_P(s: int) -> list:
    # average (40 + 60 + 100 + 3s) / 3 = 66.67 + s; forgetting ((40 + s - 100) + (60 + s - 100)) / 2 = -50 + s;
    # forward transfer (50 + 50) / 2 = 50
    return [[100, 60, 40 + s], [50, 100, 60 + s], [40, 50, 100 + s]]


def write_run(root: Path, algo: str, seed: int, P: list | None, complete: bool = True, state_complete: bool = True,
              embeddings: bool = False, stream: str = "toy", extra: dict[str, float] | None = None,
              recognition_episodes: int = 2) -> Path:
    """A run folder; ``extra`` maps held-out teammate ids to their final-checkpoint value (earlier
    checkpoints get 10 less per checkpoint)."""
    run = root / f"{stream}__{algo}__s{seed}"
    (run / "eval").mkdir(parents=True)
    n = len(TEAMMATES)
    (run / "config.json").write_text(json.dumps({"algo": algo, "seed": seed}))
    (run / "state.json").write_text(json.dumps({"finished_tasks": n if state_complete else 1, "total_tasks": n,
                                                "complete": state_complete}))
    rows = []
    for task in ([0] if algo == "oracle" else range(1, n + 1)):
        for it in range(4):
            rows.append({"task": task, "teammate": TEAMMATES[task - 1] if task else "+".join(TEAMMATES),
                         "task_steps": 100 * it, "total_steps": 400 * max(task - 1, 0) + 100 * it,
                         "train_return": 10.0 * it + seed, "shaped_return": 0.0, "steps_per_s": 1e3,
                         "loss_critic": 0.1, "loss_actor": 0.1, "epsilon": 0.5})
    rows.insert(1, {**rows[0], "train_return": None})     # an iteration without finished episodes
    (run / "curves.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if P is not None:
        checkpoints = list(range(1, len(P[0]) + 1))
        matrix = {"format": "concordctl-eval-matrix", "version": 1, "run": run.name, "stream": stream, "algo": algo,
                  "seed": seed, "metric": "sparse_return", "teammates": TEAMMATES, "checkpoints": checkpoints, "P": P,
                  "episodes": [[[v, v] if v is not None else [] for v in row] for row in P], "complete": complete,
                  "missing_checkpoints": [] if complete else [len(checkpoints)],
                  "settings": {"episodes": 2, "recognition_episodes": 2, "zero_shot": False}}
        if extra is not None:
            T = len(checkpoints)
            rows = [[v - 10.0 * (T - 1 - t) for t in range(T)] for v in extra.values()]
            matrix["extra"] = {"teammates": list(extra), "P": rows,
                               "episodes": [[[v - 1, v + 1] for v in row] for row in rows]}
        (run / "eval" / "matrix.json").write_text(json.dumps(matrix))
    if embeddings:
        # as `eval matrix` writes it: every player recognised (the held-out rows after the stream's
        # teammates), a learned embedding for the stream's teammates only
        rng = np.random.default_rng(seed)
        learned = rng.normal(size=(n, 4)) * 3
        players = TEAMMATES + list(extra or {})
        centres = np.concatenate([learned, rng.normal(size=(len(players) - n, 4)) * 3])
        predicted = [{"teammate": i, "checkpoint": n, "episode": e, "z": (centres[i] + 0.1 * rng.normal(size=4)).tolist()}
                     for i in range(len(players)) for e in range(recognition_episodes)]
        (run / "eval" / "embeddings.json").write_text(json.dumps({"teammates": players, "learned": learned.tolist(),
                                                                  "predicted": predicted}))
    return run


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("results")
    for s in SEEDS:
        write_run(root, "concord", s, concord_P(s), embeddings=True)
        write_run(root, "vanilla", s, vanilla_P(s))
        write_run(root, "oracle", s, [[110.0 + s]] * 3)   # one multi-task checkpoint
    # incomplete: the last checkpoint is missing (far below the others: it would change the numbers)
    write_run(root, "vanilla", 3, [[0, 0, None], [0, 0, None], [0, 0, None]], complete=False)
    write_run(root, "concord", 4, None, state_complete=False)             # training did not finish
    return root


@pytest.fixture(scope="module")
def report(runs):
    return build_report([str(runs / "toy__*")], out=runs / "report")


def test_every_table_and_figure_is_written(report, runs):
    out = runs / "report"
    for name in ("report.md", "table4.md", "table4.tex", "table4.csv", "table3.md", "table3.tex", "table3.csv",
                 "per_seed.csv", "figures/heatmaps_toy.png", "figures/forgetting_toy.png", "figures/curves_toy.png",
                 "figures/tsne_toy_concord.png"):
        assert (out / name).stat().st_size > 0, name
    assert not list(out.rglob(".*tmp*"))
    md = (out / "report.md").read_text()
    for link in ("table4.csv", "table3.tex", "figures/heatmaps_toy.png", "figures/forgetting_toy.png",
                 "figures/curves_toy.png", "figures/tsne_toy_concord.png"):
        assert f"({link})" in md, link
    assert (out / "figures" / "heatmaps_toy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_table4_mean_std_and_marks(report, runs):
    md = (runs / "report" / "table4.md").read_text()
    header, sep, row, counts = md.strip().splitlines()
    assert header == "| Stream | Oracle | Vanilla | Concord |"
    # Oracle 110, 111, 112: mean 111, sd 1, all above Concord's 100..102 -> "+" (p = 0.0495)
    # Vanilla 66.67 + s: mean 67.67, sd 1, all below -> "-"; Concord 101 ± 1, the reference: no mark
    assert row == "| toy | 111.00 ± 1.00 + | 67.67 ± 1.00 - | 101.00 ± 1.00 |"
    assert counts == "| +/-/~ | 1/0/0 | 0/1/0 |  |"
    assert row in (runs / "report" / "report.md").read_text()
    tex = (runs / "report" / "table4.tex").read_text()
    assert r"$67.67 \pm 1.00$ $-$" in tex and r"\toprule" in tex


def test_table3_forgetting_and_forward_transfer(report, runs):
    md = (runs / "report" / "table3.md").read_text().strip().splitlines()
    assert md[0] == "| Algorithm | toy Forg. | toy F. Transfer |"
    rows = {line.split(" | ")[0].lstrip("| "): line for line in md[2:]}
    assert rows["Oracle"] == "| Oracle | — | — |"
    # Vanilla forgetting -50, -49, -48; forward transfer 50 each; Concord 0 and 80 each
    assert rows["Vanilla"] == "| Vanilla | -49.00 ± 1.00 - | 50.00 ± 0.00 - |"
    assert rows["Concord"] == "| Concord | 0.00 ± 0.00 | 80.00 ± 0.00 |"


def test_csv_holds_every_seed(report, runs):
    with open(runs / "report" / "table4.csv") as fh:
        rows = {r["algo"]: r for r in csv.DictReader(fh)}
    assert rows["vanilla"]["seeds"] == "0;1;2" and rows["vanilla"]["mark"] == "-"
    assert [float(v) for v in rows["vanilla"]["values"].split(";")] == pytest.approx([200 / 3 + s for s in SEEDS],
                                                                                  abs=1e-3)
    assert float(rows["vanilla"]["p_value"]) == pytest.approx(0.0495, abs=1e-4)
    with open(runs / "report" / "per_seed.csv") as fh:
        per_seed = list(csv.DictReader(fh))
    assert len(per_seed) == 9
    assert {r["run"] for r in per_seed if r["algo"] == "concord"} == {f"toy__concord__s{s}" for s in SEEDS}


def test_incomplete_runs_are_reported_not_dropped(report, runs):
    assert {r.name for r in report.incomplete} == {"toy__vanilla__s3", "toy__concord__s4"}
    md = (runs / "report" / "report.md").read_text()
    assert "## Incomplete runs (excluded from the statistics)" in md
    assert "toy__vanilla__s3" in md and "missing checkpoints: 3" in md
    assert "toy__concord__s4" in md and "training stopped after 1 of 3 tasks" in md
    assert report.summary.get("toy", "vanilla", "average").seeds == [0, 1, 2]


def test_cli_json_and_table(runs, tmp_path):
    from concordctl.cli.main import app

    out = tmp_path / "rep"
    r = CliRunner().invoke(app, ["report", "--runs", str(runs / "toy__vanilla__*"), "--runs",
                                 str(runs / "toy__concord__*"), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["report"] == str(out / "report.md") and (out / "report.md").exists()
    groups = {g["algo"]: g for g in data["groups"]}
    assert set(groups) == {"concord", "vanilla"}
    assert groups["vanilla"]["seeds"] == [0, 1, 2]
    assert groups["vanilla"]["per_seed"][0]["forgetting"] == pytest.approx(-50.0)
    assert groups["vanilla"]["metrics"]["forgetting"]["mark"] == "-"
    assert groups["concord"]["metrics"]["average"]["mark"] == ""
    assert {i["run"] for i in data["incomplete"]} == {"toy__vanilla__s3", "toy__concord__s4"}
    assert data["files"]["tsne"] == [str(out / "figures" / "tsne_toy_concord.png")]


def test_no_embeddings_skips_tsne_with_a_note(tmp_path):
    for s in SEEDS:
        write_run(tmp_path, "vanilla", s, vanilla_P(s))
    rep = build_report([str(tmp_path / "toy__*")], out=tmp_path / "report", reference="vanilla")
    assert rep.files["tsne"] == []
    assert "Skipped: no complete run has `eval/embeddings.json`." in rep.report_md.read_text()
    assert "| toy | 67.67 ± 1.00 |" in (tmp_path / "report" / "table4.md").read_text()


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "concordctl.cli.main", *args], capture_output=True, text=True,
                          timeout=120)


def test_pattern_matching_nothing_is_a_clear_error(tmp_path):
    pattern = str(tmp_path / "nothing__*")
    r = cli("report", "--runs", pattern, "--out", str(tmp_path / "rep"))
    assert r.returncode == 2
    assert "error:" in r.stderr and pattern in r.stderr.replace("\n", "")
    assert not (tmp_path / "rep").exists()


def test_malformed_matrix_names_file_and_field(tmp_path):
    run = write_run(tmp_path, "concord", 0, concord_P(0))
    path = run / "eval" / "matrix.json"
    data = json.loads(path.read_text())
    data["P"][1] = [1.0, 2.0]
    path.write_text(json.dumps(data))
    with pytest.raises(ConcordError, match=r"matrix\.json: field 'P\[1\]' has 2 values, expected 3"):
        build_report([str(run)], out=tmp_path / "rep")
    data["P"][1] = [1.0, "x", 3.0]
    path.write_text(json.dumps(data))
    with pytest.raises(ConcordError, match=r"field 'P\[1\]\[1\]'"):
        build_report([str(run)], out=tmp_path / "rep")
    del data["teammates"]
    path.write_text(json.dumps(data))
    with pytest.raises(ConcordError, match=r"field 'teammates'"):
        build_report([str(run)], out=tmp_path / "rep")
    path.write_text("{not json")
    with pytest.raises(ConcordError, match=r"matrix\.json: not valid JSON"):
        build_report([str(run)], out=tmp_path / "rep")


# --- generalisation to held-out teammates (matrix.json 'extra') ---


def test_tsne_of_a_run_with_held_out_rows(tmp_path):
    """A Concord run evaluated with eval.extra recognises the held-out teammates too: its
    embeddings.json names them after the stream's teammates, with predictions but no learned
    embedding. The report reads it and draws the t-SNE; a learned list longer than the teammates
    is still an error naming the field."""
    for s in SEEDS:
        write_run(tmp_path, "concord", s, concord_P(s), embeddings=True, extra={"human/h-proxy": 50.0 + s},
                  recognition_episodes=3)
    rep = build_report([str(tmp_path / "toy__*")], out=tmp_path / "report")
    assert [p.name for p in rep.files["tsne"]] == ["tsne_toy_concord.png"]
    path = tmp_path / "toy__concord__s0" / "eval" / "embeddings.json"
    data = json.loads(path.read_text())
    assert len(data["teammates"]) == len(data["learned"]) + 1
    data["learned"] += data["learned"][:2]
    path.write_text(json.dumps(data))
    with pytest.raises(ConcordError, match=r"embeddings\.json: field 'learned' must hold 1 to 4 lists"):
        build_report([str(tmp_path / "toy__*")], out=tmp_path / "report2")

BC0, BC1, SP9 = "human/bc-0", "human/bc-1", "toy/sp-9/final"


def concord_extra(s: int) -> dict:
    return {BC0: 90.0 + s, BC1: 60.0 + 2 * s}          # 91 ± 1, 62 ± 2; mean per seed 75 + 1.5 s


def vanilla_extra(s: int) -> dict:
    return {BC0: 30.0 + s, BC1: 61.0 + 2 * s}          # 31 ± 1 (all below: "-"), 63 ± 2 (interleaved: "~")


@pytest.fixture(scope="module")
def heldout_runs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("heldout")
    for s in SEEDS:
        write_run(root, "concord", s, concord_P(s), extra=concord_extra(s))
        write_run(root, "vanilla", s, vanilla_P(s), extra=vanilla_extra(s))
    # incomplete, with a held-out teammate nobody else has: must not appear
    write_run(root, "vanilla", 3, [[0, 0, None], [0, 0, None], [0, 0, None]], complete=False,
              extra={"human/bc-9": 0.0})
    return root


@pytest.fixture(scope="module")
def heldout_report(heldout_runs):
    return build_report([str(heldout_runs / "toy__*")], out=heldout_runs / "report")


def test_heldout_table_mean_std_and_marks(heldout_report, heldout_runs):
    out = heldout_runs / "report"
    lines = (out / "heldout.md").read_text().strip().splitlines()
    assert lines[0] == "| Stream | Teammate | Vanilla | Concord |"
    # Vanilla per-seed means (30 + s + 61 + 2 s) / 2 = 45.5, 47, 48.5; Concord 75, 76.5, 78: all below -> "-"
    assert lines[2:] == ["| toy | human/bc-0 | 31.00 ± 1.00 - | 91.00 ± 1.00 |",
                         "| toy | human/bc-1 | 63.00 ± 2.00 ~ | 62.00 ± 2.00 |",
                         "| toy | mean over held-out teammates | 47.00 ± 1.50 - | 76.50 ± 1.50 |"]
    tex = (out / "heldout.tex").read_text()
    assert r"$31.00 \pm 1.00$ $-$" in tex and r"$63.00 \pm 2.00$ $\sim$" in tex and r"\toprule" in tex
    with open(out / "heldout.csv") as fh:
        rows = {(r["teammate"], r["algo"]): r for r in csv.DictReader(fh)}
    assert rows[(BC0, "vanilla")]["seeds"] == "0;1;2" and rows[(BC0, "vanilla")]["mark"] == "-"
    assert [float(v) for v in rows[(BC1, "concord")]["values"].split(";")] == [60.0, 62.0, 64.0]
    assert float(rows[(BC0, "vanilla")]["p_value"]) == pytest.approx(0.0495, abs=1e-4)
    assert rows[("mean over held-out teammates", "vanilla")]["values"] == "45.5;47;48.5"
    assert rows[(BC0, "concord")]["mark"] == "" and "human/bc-9" not in (out / "heldout.csv").read_text()
    md = (out / "report.md").read_text()
    section = md[md.index("## Generalisation to held-out teammates"):]
    assert md.index("## Table 3 analogue") < md.index("## Generalisation to held-out teammates") \
        < md.index("## P matrices")
    assert "final checkpoint" in section.split("\n\n")[1]
    for line in lines:
        assert line in section
    for link in ("heldout.md", "heldout.tex", "heldout.csv"):
        assert f"({link})" in section
    assert heldout_report.files["heldout"] == [out / "heldout.md", out / "heldout.tex", out / "heldout.csv"]


def test_no_extra_no_heldout_files(report, runs):
    out = runs / "report"
    md = (out / "report.md").read_text()
    assert "## Generalisation to held-out teammates" in md
    assert "No held-out teammates were evaluated (pass --extra to concordctl eval matrix)" in md
    assert not list(out.glob("heldout.*"))
    assert report.heldout is None and report.files["heldout"] == []
    assert report.to_json()["heldout"] == []


def test_heldout_union_shows_na(tmp_path):
    # Concord seeds also met SP9, Vanilla did not: the union has it, Vanilla's cell is n/a, and the mean
    # row covers only the teammates every run has (BC0, BC1), so both algorithms' means stay comparable
    for s in SEEDS:
        write_run(tmp_path, "concord", s, concord_P(s), extra={**concord_extra(s), SP9: 50.0})
        write_run(tmp_path, "vanilla", s, vanilla_P(s), extra=vanilla_extra(s))
    write_run(tmp_path, "oracle", 0, [[110.0]] * 3)       # no held-out teammates at all
    rep = build_report([str(tmp_path / "toy__*")], out=tmp_path / "report")
    lines = (tmp_path / "report" / "heldout.md").read_text().strip().splitlines()
    assert lines[0] == "| Stream | Teammate | Oracle | Vanilla | Concord |"
    assert lines[4] == "| toy | toy/sp-9/final | n/a | n/a | 50.00 ± 0.00 |"
    assert lines[5] == "| toy | mean over held-out teammates | n/a | 47.00 ± 1.50 - | 76.50 ± 1.50 |"
    assert rep.heldout.mean_teammates["toy"] == [BC0, BC1]
    assert "the mean row covers only those that every run with held-out teammates has" in rep.report_md.read_text()
    data = rep.to_json()["heldout"][0]
    assert data["teammates"] == [BC0, BC1, SP9]
    assert data["algos"]["vanilla"]["teammates"][SP9]["values"] == []
    assert data["algos"]["concord"]["teammates"][SP9]["mean"] == 50.0


def test_cli_json_has_heldout(heldout_runs, tmp_path):
    from concordctl.cli.main import app

    r = CliRunner().invoke(app, ["report", "--runs", str(heldout_runs / "toy__*"), "--out", str(tmp_path / "r"),
                                 "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    (toy,) = data["heldout"]
    assert toy["stream"] == "toy" and toy["teammates"] == [BC0, BC1]
    assert toy["algos"]["vanilla"]["teammates"][BC0]["mark"] == "-"
    assert toy["algos"]["vanilla"]["mean"]["mean"] == pytest.approx(47.0)
    assert data["files"]["heldout"] == [str(tmp_path / "r" / f"heldout.{e}") for e in ("md", "tex", "csv")]
    vanilla = next(g for g in data["groups"] if g["algo"] == "vanilla")
    assert vanilla["per_seed"][2]["heldout_final"] == {BC0: 32.0, BC1: 65.0}


@pytest.mark.parametrize("change, match", [
    (lambda x: x["P"].pop(), r"field 'extra\.P' has 1 rows, expected 2 \(one per extra teammate\)"),
    (lambda x: x["P"][1].pop(), r"field 'extra\.P\[1\]' has 2 values, expected 3"),
    (lambda x: x["P"][0].__setitem__(2, "x"), r"field 'extra\.P\[0\]\[2\]' is 'x'"),
    (lambda x: x["P"][0].__setitem__(2, None), r"field 'extra\.P\[0\]\[2\]' is null but 'complete' is true"),
    (lambda x: x.__setitem__("teammates", [BC0, BC0]), r"field 'extra\.teammates' lists 'human/bc-0' more"),
    (lambda x: x.__setitem__("teammates", "human/bc-0"), r"field 'extra\.teammates'"),
    (lambda x: x["episodes"].pop(), r"field 'extra\.episodes' has 1 rows, expected 2"),
    (lambda x: x["episodes"][0].__setitem__(0, ["a"]), r"field 'extra\.episodes\[0\]\[0\]'"),
])
def test_malformed_extra_names_file_and_field(tmp_path, change, match):
    run = write_run(tmp_path, "concord", 0, concord_P(0), extra=concord_extra(0))
    path = run / "eval" / "matrix.json"
    data = json.loads(path.read_text())
    change(data["extra"])
    path.write_text(json.dumps(data))
    with pytest.raises(ConcordError, match=r"matrix\.json: " + match):
        build_report([str(run)], out=tmp_path / "rep")


def test_malformed_extra_is_a_cli_error(tmp_path):
    run = write_run(tmp_path, "concord", 0, concord_P(0), extra=concord_extra(0))
    path = run / "eval" / "matrix.json"
    data = json.loads(path.read_text())
    data["extra"] = [1, 2]
    path.write_text(json.dumps(data))
    r = cli("report", "--runs", str(run), "--out", str(tmp_path / "rep"))
    assert r.returncode == 2
    err = r.stderr.replace("\n", "")
    assert "error:" in err and str(path) in err and "field 'extra' is list" in err


def test_every_registered_learner_gets_a_column_with_no_edit_to_the_report(tmp_path):
    """A learner added to the registry (L2, MAS, A-GEM among them) appears in the tables by its
    ``--algo`` name, marked against the reference, without the report knowing it."""
    from concordctl.learners.registry import LEARNERS
    from concordctl.report.tables import algo_name

    root = tmp_path / "results"
    for i, algo in enumerate(LEARNERS):
        for s in SEEDS:
            write_run(root, algo, s, [[50.0 + i + s]] * 3 if algo == "oracle" else
                      [[v + i for v in row] for row in vanilla_P(s)])
    build_report([str(root / "toy__*")], out=tmp_path / "report")
    header = (tmp_path / "report" / "table4.md").read_text().splitlines()[0]
    assert all(f" {algo_name(a)} |" in header for a in LEARNERS), header
    assert {"l2", "mas", "agem"} <= set(LEARNERS)
    with open(tmp_path / "report" / "table4.csv") as fh:
        rows = {r["algo"]: r for r in csv.DictReader(fh)}
    assert set(rows) == set(LEARNERS) and rows["agem"]["seeds"] == "0;1;2"
    table3 = (tmp_path / "report" / "table3.md").read_text()
    assert all(f"| {algo_name(a)} |" in table3 for a in LEARNERS)


# --- the return with each teammate after the whole stream (the paper's Fig. 5a analogue) ---

def test_final_return_figure_and_its_data_are_the_matrices_last_columns(heldout_report, heldout_runs):
    out = heldout_runs / "report"
    png, data = out / "figures" / "final_toy.png", out / "figures" / "final_toy.csv"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    assert "## Return with each teammate after the whole stream (the paper's Fig. 5a)" in md
    assert "(figures/final_toy.png)" in md and "(figures/final_toy.csv)" in md
    with data.open() as f:
        got = {(r["run"], r["teammate"]): (r["held_out"], float(r["value"])) for r in csv.DictReader(f)}
    want = {}
    for s in SEEDS:   # read back from the matrices themselves, not from the fixture's formulas
        for algo in ("concord", "vanilla"):
            m = json.loads((heldout_runs / f"toy__{algo}__s{s}" / "eval" / "matrix.json").read_text())
            want.update({(m["run"], t): ("false", row[-1]) for t, row in zip(m["teammates"], m["P"])})
            want.update({(m["run"], t): ("true", row[-1]) for t, row in zip(m["extra"]["teammates"], m["extra"]["P"])})
    assert got == want          # the incomplete run (and its human/bc-9) is left out
    assert len(got) == 2 * len(SEEDS) * (len(TEAMMATES) + 2)


def test_final_return_bars_are_the_seed_means(heldout_runs, tmp_path, monkeypatch):
    from concordctl.report import figures

    drawn = {}
    monkeypatch.setattr(figures, "save_figure", lambda fig, path: drawn.setdefault(path.name, fig) and path)
    build_report([str(heldout_runs / "toy__*")], out=tmp_path / "report")
    ax = drawn["final_toy.png"].axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == ["1. mep-0", "2. mep-1", "3. hsp-0", "bc-0 (held-out)", "bc-1 (held-out)"]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]   # one bar container per algorithm, in its order
    heights = {name: [b.get_height() for b in c] for name, c in zip(legend, ax.containers, strict=True)}
    final = {"Concord": [np.mean([concord_P(s)[i][-1] for s in SEEDS]) for i in range(3)] + [91.0, 62.0],
             "Vanilla": [np.mean([vanilla_P(s)[i][-1] for s in SEEDS]) for i in range(3)] + [31.0, 63.0]}
    assert set(heights) == set(final)
    for algo, want in final.items():
        assert np.allclose(heights[algo], want), algo


def test_final_return_figure_without_held_out_teammates(report, runs):
    with (runs / "report" / "figures" / "final_toy.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["held_out"] for r in rows} == {"false"}
    oracle = [float(r["value"]) for r in rows if r["algo"] == "oracle" and r["seed"] == "1"]
    assert oracle == [111.0] * 3      # its one multi-task checkpoint


# ---------------------------------------------------------------- learning each teammate: P_t(t)

def test_own_turn_table_means_marks_and_per_teammate_cells(report, runs):
    out = runs / "report"
    md = (out / "plasticity.md").read_text().strip().splitlines()
    # Concord's diagonal is 100 + s everywhere: 101 ± 1; Vanilla's 100, 100, 100 + s: means 100, 100.33,
    # 100.67, which interleave with Concord's 100, 101, 102: no significant difference
    assert md[0] == "| Stream | Vanilla | Concord |"  # Oracle's one checkpoint is no diagonal: left out
    assert md[2] == "| toy | 100.33 ± 0.33 ~ | 101.00 ± 1.00 |"
    rows = {line.split(" | ")[0].lstrip("| "): line for line in md if line.startswith("| toy/")}
    # own turn / after the stream, means over seeds: Vanilla forgets mep-0 (100 -> 40 + s)
    assert rows["toy/mep-0/final"] == "| toy/mep-0/final | 100.0 / 41.0 | 101.0 / 101.0 |"
    assert rows["toy/hsp-0/final"] == "| toy/hsp-0/final | 101.0 / 101.0 | 101.0 / 101.0 |"
    text = (out / "report.md").read_text()
    assert "## Learning each teammate: P_t(t)" in text and "(plasticity.csv)" in text
    assert "Left out (not one checkpoint per teammate): `toy__oracle__s0`" in text
    with (out / "plasticity.csv").open() as f:
        got = list(csv.DictReader(f))
    assert len(got) == 2 * 3 * 3  # Vanilla and Concord, 3 seeds, 3 teammates
    v2 = {r["teammate"]: r for r in got if r["algo"] == "vanilla" and r["seed"] == "2"}
    assert float(v2["toy/mep-0/final"]["own_turn"]) == 100 and float(v2["toy/mep-0/final"]["final"]) == 42
    assert report.to_json()["plasticity"][0]["algos"]["concord"]["mean"]["values"] == [100.0, 101.0, 102.0]


def test_own_turn_marks_a_learner_that_does_not_learn(tmp_path):
    for s in SEEDS:
        write_run(tmp_path, "concord", s, concord_P(s))
        # learns nothing in its own turn (10 + s on the diagonal), so nothing to forget
        write_run(tmp_path, "ewc", s, [[10 + s, 10, 10], [5, 10 + s, 10], [5, 5, 10 + s]])
    build_report([str(tmp_path / "toy__*")], out=tmp_path / "rep")
    md = (tmp_path / "rep" / "plasticity.md").read_text()
    assert "| toy | 11.00 ± 1.00 - | 101.00 ± 1.00 |" in md


def test_training_time_from_state_json(tmp_path):
    runs = []
    for s, (sps, machines) in enumerate([(3000.0, ["AMD EPYC, 2 cores, no bfloat16, torch 2.13.0+cpu, 1 thread"]),
                                         (1500.0, None)]):
        run = write_run(tmp_path, "concord", s, concord_P(s))
        state = {"finished_tasks": 3, "total_tasks": 3, "complete": True, "total_steps": 12_000_000,
                 "steps_per_s": sps, "seconds": {"rollout": 400.0, "critic": 800.0, "recogniser": 300.0,
                                                 "total": 12_000_000 / sps}}
        if machines:
            state["machines"] = machines
        (run / "state.json").write_text(json.dumps(state))
        runs.append(run)
    rep = build_report([str(tmp_path / "toy__*")], out=tmp_path / "rep")
    md = (tmp_path / "rep" / "throughput.md").read_text().strip().splitlines()
    assert md[0] == "| run | env steps | env steps/s | wall time | rollout (s) | critic (s) | recogniser (s) | machine |"
    assert md[2] == ("| `toy__concord__s0` | 12,000,000 | 3,000 | 1 h 07 min | 400 | 800 | 300 "
                     "| AMD EPYC, 2 cores, no bfloat16, torch 2.13.0+cpu, 1 thread |")
    assert md[3] == "| `toy__concord__s1` | 12,000,000 | 1,500 | 2 h 13 min | 400 | 800 | 300 |  |"
    assert "## Training time" in rep.report_md.read_text()
    with (tmp_path / "rep" / "throughput.csv").open() as f:
        got = list(csv.DictReader(f))
    assert [float(r["seconds_total"]) for r in got] == [4000.0, 8000.0] and got[1]["machines"] == ""


def test_no_recorded_time_no_training_time_section(report, runs):
    # the fixture's state.json files record no seconds
    assert not (runs / "report" / "throughput.md").exists()
    assert "## Training time" not in (runs / "report" / "report.md").read_text()
