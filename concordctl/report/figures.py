"""The report's figures (seaborn / matplotlib on the Agg backend, no display needed): P-matrix
heatmaps (the paper's Fig. 12-15), the t-SNE of learned and recognised embeddings (Fig. 3), learning
curves, the forgetting bars (Fig. 4b) and the return with each teammate after the whole stream (Fig. 5a)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from concordctl.fileio import save_figure  # noqa: E402


def _palette(n: int) -> list:
    import seaborn as sns

    return sns.color_palette("tab10" if n <= 10 else "tab20" if n <= 20 else "husl", n)


def teammate_labels(teammates: Sequence[str]) -> list[str]:
    """Short axis labels for a stream's teammates: ``1. mep-0`` for ``coordination_ring/mep-0/final``
    (the full id where two short ones would be the same)."""
    from concordctl.streams.spec import default_label

    short = ["+".join(default_label(x) for x in t.split("+")) for t in teammates]
    if len(set(short)) < len(short):
        short = list(teammates)
    return [f"{i + 1}. {name}" for i, name in enumerate(short)]


def p_heatmaps(stream: str, panels: Sequence[tuple[str, np.ndarray, list[int], int]], metric: str,
               path: Path, teammates: Sequence[str] | None = None) -> Path:
    """Side-by-side heatmaps of mean P matrices, one panel per algorithm ``(name, P [N, T], checkpoints,
    seeds)``, on one colour scale; row = teammate (named by ``teammates`` on the first panel), column =
    checkpoint after training on that task."""
    import seaborn as sns

    finite = np.concatenate([p[np.isfinite(p)] for _, p, _, _ in panels])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    n = max(p.shape[0] for _, p, _, _ in panels)
    widths = [p.shape[1] for _, p, _, _ in panels]
    names = teammate_labels(teammates) if teammates is not None and len(teammates) == n else None
    margin = 0.07 * max((len(x) for x in names), default=0) if names else 0.0  # inches for the row names
    fig, axes = plt.subplots(1, len(panels), squeeze=False, gridspec_kw={"width_ratios": widths},
                             figsize=(0.6 * sum(widths) + 2.2 * len(panels) + 1 + margin, 0.5 * n + 2))
    fmt = ".2f" if metric == "win_rate" or vmax <= 1 else ".0f"
    for k, (ax, (name, P, checkpoints, seeds)) in enumerate(zip(axes[0], panels)):
        last = k == len(panels) - 1
        rows = names if names is not None and P.shape[0] == n else list(range(1, P.shape[0] + 1))
        sns.heatmap(P, ax=ax, annot=P.shape[0] <= 16, fmt=fmt, cmap="viridis", vmin=vmin, vmax=vmax, square=False,
                    xticklabels=checkpoints, yticklabels=rows if k == 0 else False, cbar=last,
                    cbar_kws={"label": f"mean {metric.replace('_', ' ')}"} if last else None, mask=~np.isfinite(P))
        if k == 0:
            ax.tick_params(axis="y", rotation=0)
        ax.set_title(f"{name} ({seeds} seed{'s' if seeds != 1 else ''})")
        ax.set_xlabel("after training on task")
        ax.set_ylabel("teammate" if k == 0 else "")
    fig.suptitle(f"{stream}: P_i(t), mean over seeds")
    return save_figure(fig, path)


# a t-SNE of two teammates (two stars over a few dots) or of fewer points shows nothing a reader can use
TSNE_MIN_TEAMMATES = 3
TSNE_MIN_POINTS_PER_TEAMMATE = 3  # the learned embedding and two recognised episodes


def tsne_skip_reason(n_teammates: int, n_points: int) -> Optional[str]:
    """Why a t-SNE of ``n_points`` embeddings (learned + predicted) of ``n_teammates`` is not drawn,
    or None when it is."""
    need = TSNE_MIN_POINTS_PER_TEAMMATE * max(n_teammates, TSNE_MIN_TEAMMATES)
    if n_teammates < TSNE_MIN_TEAMMATES or n_points < need:
        return (f"{n_teammates} teammates and {n_points} embeddings are too few for a t-SNE (it needs "
                f"{TSNE_MIN_TEAMMATES} teammates or more and {TSNE_MIN_POINTS_PER_TEAMMATE} points a teammate "
                "to show clusters); the embeddings are in eval/embeddings.json")
    return None


def tsne_embeddings(title: str, teammates: list[str], learned: np.ndarray, predicted: np.ndarray,
                    predicted_teammate: np.ndarray, path: Path, random_state: int = 0) -> Optional[Path]:
    """t-SNE of the learned embeddings (stars) together with the recogniser's per-episode predictions
    (dots, drawn over the stars), coloured by teammate (the paper's Fig. 3); None when
    :func:`tsne_skip_reason` gives a reason."""
    from sklearn.manifold import TSNE

    X = np.concatenate([learned, predicted], axis=0)
    n = X.shape[0]
    if tsne_skip_reason(len(teammates), n) is not None:
        return None
    perplexity = float(min(30.0, max(1.0, (n - 1) / 3)))  # scikit-learn needs perplexity < number of points
    xy = TSNE(n_components=2, perplexity=perplexity, init="pca" if X.shape[1] >= 2 else "random",
              random_state=random_state).fit_transform(X)
    colours = _palette(len(teammates))
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    k = len(learned)
    for i, name in enumerate(teammates):
        pts = xy[k:][predicted_teammate == i]
        if len(pts):
            ax.scatter(pts[:, 0], pts[:, 1], s=22, color=colours[i], alpha=0.8, edgecolor="white", linewidth=0.4,
                       zorder=3)
        if i >= k:  # a held-out teammate (eval.extra): recognised, never learned, so no star
            ax.scatter([], [], s=22, color=colours[i], label=f"{i + 1}: {name} (held out)")
            continue
        ax.scatter(xy[i, 0], xy[i, 1], s=220, marker="*", color=colours[i], edgecolor="black", linewidth=0.8,
                   alpha=0.6, zorder=2, label=f"{i + 1}: {name}")
        ax.annotate(str(i + 1), xy[i], textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax.set_title(f"{title}\nstars: learned embeddings, dots: recogniser predictions (perplexity {perplexity:.1f})",
                 fontsize=10)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), title="teammate", title_fontsize=8)
    return save_figure(fig, path)


def learning_curves(stream: str, panels: Sequence[tuple[str, list[tuple[int, list[dict]]]]], path: Path) -> Path:
    """Training return against total env steps, one panel per algorithm ``(name, [(seed, curve rows)])``,
    one line per seed and task, coloured by task (the teammate trained on)."""
    labels: dict[int, str] = {}
    for _, runs in panels:
        for _, rows in runs:
            for row in rows:
                labels.setdefault(row["task"], row["teammate"])
    tasks = sorted(labels)
    colours = dict(zip(tasks, _palette(len(tasks))))
    fig, axes = plt.subplots(1, len(panels), squeeze=False, sharey=True, figsize=(5 * len(panels) + 2.5, 4))
    for ax, (name, runs) in zip(axes[0], panels):
        for _, rows in runs:
            for task in tasks:
                pts = [(r["total_steps"], r["train_return"]) for r in rows if r["task"] == task]
                if pts:
                    x, y = zip(*pts)
                    ax.plot(x, y, color=colours[task], linewidth=1, alpha=0.8)
        ax.set_title(f"{name} ({len(runs)} seed{'s' if len(runs) != 1 else ''})")
        ax.set_xlabel("total env steps")
    axes[0][0].set_ylabel("train return")
    handles = [plt.Line2D([], [], color=colours[t], label="0: all teammates" if t == 0 else f"{t}: {labels[t]}") for t in tasks]
    axes[0][-1].legend(handles=handles, fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), title="task")
    fig.suptitle(f"{stream}: learning curves by task")
    return save_figure(fig, path)


def forgetting_bars(stream: str, bars: Sequence[tuple[str, np.ndarray]], metric: str, path: Path,
                    labels: Sequence[str] | None = None) -> Optional[Path]:
    """Per teammate, the highest test score from its task on minus the final one, mean over seeds with the
    std as error bar, one bar colour per algorithm ``(name, values [seeds, N])`` (the paper's Fig. 4b);
    ``labels`` name the teammates on the x axis (P&P, P&E, ... on 4m).  The last teammate is left out:
    its task ends the stream, so its final score is its best and it cannot be forgotten.  None with a
    single teammate."""
    import pandas as pd
    import seaborn as sns

    n = max(values.shape[1] for _, values in bars) - 1
    if n < 1:
        return None
    names = teammate_labels(labels)[:n] if labels is not None and len(labels) == n + 1 else \
        [str(i + 1) for i in range(n)]
    rows = [{"teammate": names[i], "algorithm": name, "value": float(v)}
            for name, values in bars for seed_values in values for i, v in enumerate(seed_values[:n])
            if np.isfinite(v)]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * n * len(bars) + 3.0), 4.5))
    sns.barplot(data=pd.DataFrame(rows, columns=["teammate", "algorithm", "value"]), x="teammate", y="value",
                hue="algorithm", order=names, errorbar="sd", ax=ax)
    long = n > 6 or max(len(x) for x in names) > 14
    ax.set_xticks(range(n))
    ax.set_xticklabels(names, rotation=30 if long else 0, ha="right" if long else "center", fontsize=8)
    score = metric.replace("_", " ")
    ax.set_ylabel(f"forgotten {score}\n(best after its task - final)", fontsize=10)
    ax.set_xlabel("teammate (the last, trained on at the end, cannot be forgotten: not shown)", fontsize=9)
    ax.set_title(f"{stream}: forgetting per teammate (mean over seeds, error bar: std)", fontsize=10)
    return save_figure(fig, path)


def final_return_bars(stream: str, rows: Sequence[dict], teammates: Sequence[str], held_out: Sequence[str],
                      algos: Sequence[str], metric: str, path: Path) -> Path:
    """The return with each teammate after the whole stream (the paper's Fig. 5a, there on human
    partners): per teammate a group of bars, one per algorithm, the mean over seeds of its value at the
    final checkpoint with the std as error bar.  ``rows`` are ``{"teammate", "algorithm", "seed",
    "value"}``; ``teammates`` are the stream's, in stream order, and ``held_out`` those from outside
    the stream (``eval matrix --extra``), drawn after them on a grey band and marked ``(held-out)``."""
    import pandas as pd
    import seaborn as sns

    names = teammate_labels(teammates)
    for t in held_out:  # the full id where the short name is taken
        short = default_label_of(t)
        names.append(f"{short if all(not x.endswith('. ' + short) for x in names) else t} (held-out)")
    by_id = dict(zip(list(teammates) + list(held_out), names))
    frame = pd.DataFrame([{"teammate": by_id[r["teammate"]], "algorithm": r["algorithm"], "value": r["value"]}
                          for r in rows if np.isfinite(r["value"])], columns=["teammate", "algorithm", "value"])
    n = len(names)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * n * len(algos) + 3.0), 4.5))
    if held_out:
        ax.axvspan(len(teammates) - 0.5, n - 0.5, color="0.92", zorder=0)
    sns.barplot(data=frame, x="teammate", y="value", hue="algorithm", order=names, hue_order=list(algos),
                errorbar="sd", ax=ax)
    sns.move_legend(ax, "center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, title="algorithm", title_fontsize=8)
    long = n > 6 or max(len(x) for x in names) > 14
    ax.set_xticks(range(n))
    ax.set_xticklabels(names, rotation=30 if long else 0, ha="right" if long else "center", fontsize=8)
    ax.set_xlim(-0.5, n - 0.5)
    ax.set_ylabel(f"{metric.replace('_', ' ')} after the whole stream", fontsize=10)
    ax.set_xlabel("teammate (stream order" + ("; grey: held-out, not in the stream)" if held_out else ")"), fontsize=9)
    ax.set_title(f"{stream}: return with each teammate at the final checkpoint (mean over seeds, error bar: std)",
                 fontsize=10)
    return save_figure(fig, path)


def default_label_of(teammate: str) -> str:
    """The short name of a zoo id (``h-proxy`` for ``cramped_room/h-proxy/final``)."""
    from concordctl.streams.spec import default_label

    return "+".join(default_label(x) for x in teammate.split("+"))
