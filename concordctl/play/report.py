"""``report --study DIR``: the human study's figures (the paper's Fig. 5 analogues) from its saved answers.

* Fig. 5(a): each method's return with the people who played it: the mean over participants of
  their mean score in complete games, with the standard error over participants; the counts of
  participants and games beside each bar.
* Fig. 5(b): for every pair of methods a participant compared (the preference question between
  their last two partners), the share of those comparisons won by the row method minus the share
  won by the column method (from -1 to 1; the matrix is antisymmetric), with the number of
  comparisons in each cell. Pairs nobody compared are left blank.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from concordctl.errors import ConcordError
from concordctl.fileio import read_json, save_figure, write_json, write_text

__all__ = ["study_summary", "study_report"]


def _answers(folder: Path) -> list[dict]:
    files = sorted((folder / "answers").glob("*.json"))
    if not files:
        raise ConcordError(f"{folder}: no answers/*.json; --study takes a study folder written by "
                           "`concordctl play study` (<out>/<name>/)")
    out = []
    for f in files:
        try:
            rec = read_json(f, "answers file")
            rec["order"], rec["games"], rec["answers"]  # noqa: B018 - the fields a report reads
        except (ValueError, KeyError, TypeError) as exc:
            raise ConcordError(f"{f}: damaged answers file ({exc.__class__.__name__}: {exc})") from None
        out.append(rec)
    return out


def study_summary(folder: Path) -> dict:
    folder = Path(folder)
    recs = _answers(folder)
    methods: list[str] = []
    for r in recs:
        for m in r["order"]:
            if m not in methods:
                methods.append(m)
    methods.sort()
    per: dict[str, dict] = {m: {"participants": {}, "games": 0, "ratings": []} for m in methods}
    for r in recs:
        for g in r["games"]:
            if g.get("complete") and g["method"] in per:
                per[g["method"]]["participants"].setdefault(r["participant"], []).append(float(g["score"]))
                per[g["method"]]["games"] += 1
        for a in r["answers"]:
            if a.get("rating") is not None:
                per[a["rated"]]["ratings"].append(int(a["rating"]))
    returns = {}
    for m in methods:
        means = [float(np.mean(v)) for v in per[m]["participants"].values()]
        returns[m] = {"mean": float(np.mean(means)) if means else None,
                      "sem": float(np.std(means, ddof=1) / np.sqrt(len(means))) if len(means) > 1 else None,
                      "participants": len(means), "games": per[m]["games"],
                      "rating_mean": float(np.mean(per[m]["ratings"])) if per[m]["ratings"] else None,
                      "ratings": len(per[m]["ratings"])}
    k = len(methods)
    wins = np.zeros((k, k))
    for r in recs:
        for a in r["answers"]:
            i, j = methods.index(a["previous"]), methods.index(a["current"])
            w = methods.index(a["preferred"])
            wins[w, j if w == i else i] += 1
    n = wins + wins.T
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = np.where(n > 0, (wins - wins.T) / n, np.nan)
    return {"study": folder.name, "methods": methods, "participants": len(recs),
            "games": sum(len([g for g in r["games"] if g.get("complete")]) for r in recs),
            "incomplete_games": sum(len([g for g in r["games"] if not g.get("complete")]) for r in recs),
            "answers": sum(len(r["answers"]) for r in recs), "returns": returns,
            "preference_difference": [[None if np.isnan(x) else float(x) for x in row] for row in diff],
            "comparisons": n.astype(int).tolist()}


def study_report(folder: Path, out: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = study_summary(folder)
    out = Path(out)
    methods, k = s["methods"], len(s["methods"])
    # Fig. 5(a)
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * k, 3.6))
    means = [s["returns"][m]["mean"] or 0.0 for m in methods]
    sems = [s["returns"][m]["sem"] or 0.0 for m in methods]
    ax.bar(methods, means, yerr=sems, capsize=4, color="#5b8bd6")
    for x, m in enumerate(methods):
        r = s["returns"][m]
        ax.text(x, 0, f"n={r['participants']}\n{r['games']} games", ha="center", va="bottom", fontsize=8,
                color="white" if means[x] > 0.15 * max(max(means), 1) else "black")
    ax.set_ylabel("return with people")
    ax.set_title(f"(a) return with humans: {s['participants']} participants, {s['games']} games", fontsize=9)
    fig5a = save_figure(fig, out / "fig5a_return.png")
    # Fig. 5(b)
    fig, ax = plt.subplots(figsize=(1.8 + 1.1 * k, 1.4 + 1.0 * k))
    d = np.array([[np.nan if v is None else v for v in row] for row in s["preference_difference"]])
    im = ax.imshow(d, cmap="RdBu", vmin=-1, vmax=1)
    for i in range(k):
        for j in range(k):
            n = s["comparisons"][i][j]
            if n:
                ax.text(j, i, f"{d[i, j]:+.2f}\n(n={n})", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(k), methods)
    ax.set_yticks(range(k), methods)
    ax.set_xlabel("column method")
    ax.set_ylabel("row method")
    ax.set_title(f"(b) prefer row over column minus the reverse\n{s['participants']} participants, "
                 f"{s['answers']} answers", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.8)
    fig5b = save_figure(fig, out / "fig5b_preference.png")
    rows = ["| method | return (mean ± s.e.) | participants | games | rating (n) |", "|---|---|---|---|---|"]
    for m in methods:
        r = s["returns"][m]
        ret = "-" if r["mean"] is None else f"{r['mean']:.1f}" + ("" if r["sem"] is None else f" ± {r['sem']:.1f}")
        rating = "-" if r["rating_mean"] is None else f"{r['rating_mean']:.2f} ({r['ratings']})"
        rows.append(f"| {m} | {ret} | {r['participants']} | {r['games']} | {rating} |")
    md = [f"# Human study {s['study']}", "",
          f"{s['participants']} participants, {s['games']} complete games ({s['incomplete_games']} ended early, "
          f"left out), {s['answers']} preference answers.", "", *rows, "",
          "![Fig. 5(a)](fig5a_return.png)", "", "![Fig. 5(b)](fig5b_preference.png)", ""]
    write_text(out / "study.md", "\n".join(md))
    write_json(out / "study.json", s)
    s["files"] = [str(fig5a), str(fig5b), str(out / "study.md"), str(out / "study.json")]
    return s
