"""What ``zoo crossplay`` and ``zoo diversity`` measure about a zoo's members, and the files they write.

* :func:`crossplay_returns` / :func:`crossplay`: the mean sparse return of every ordered pair of
  members (row: chef 1's member, column: chef 2's), all pairs in one batch; a CSV and a heatmap.
* :func:`diversity_points` / :func:`diversity`: each member's per-episode action distribution in
  self-play, one point per episode and chef, placed by t-SNE (the paper's Fig. 11), and how well
  the members separate; the coordinates as CSV and a scatter plot.

The ``crossplay`` / ``diversity`` functions read the members from a zoo file, check the output
folder before the work, and write every file atomically; the ``*_returns`` / ``*_points`` ones
compute from a :class:`~concordctl.teammates.play.Team` and write nothing.
"""

from __future__ import annotations

import csv
import fnmatch
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from concordctl.errors import ConcordError


def select_ids(z, ids: Optional[str]) -> list[str]:
    """Policy ids of the open zoo ``z``: the comma-separated ``ids`` (fnmatch patterns), else every policy."""
    every = z.ids()
    if ids:
        picked = []
        for pattern in ids.split(","):
            hits = [i for i in every if fnmatch.fnmatchcase(i, pattern.strip())]
            if not hits:
                raise ConcordError(f"{z.path}: --ids {pattern.strip()!r} matches no policy")
            picked += [h for h in hits if h not in picked]
        return picked
    if not every:
        raise ConcordError(f"{z.path}: no policy to play")
    return every


def load_members(zoo: Path, ids: Optional[str], command: str):
    """The chosen members of ``zoo``, their layout (one for all) and a Team that plays them."""
    from concordctl.teammates.play import Team
    from concordctl.teammates.store import Zoo

    with Zoo(zoo) as z:
        chosen = select_ids(z, ids)
        records = [z.policy(i) for i in chosen]
    layouts = {r.layout for r in records}
    if len(layouts) != 1:
        raise ConcordError(f"{command} needs members of one layout; got {', '.join(sorted(layouts))} (use --ids)")
    return chosen, layouts.pop(), Team.from_records(records)


def _writable(folder: Path) -> Path:
    """``--out-dir`` checked before the work: a folder that exists or can be created, writable."""
    from concordctl.fileio import ensure_writable_dir

    return ensure_writable_dir(folder, "--out-dir")


def _save_figure(path: Path, draw, size: tuple[float, float]) -> None:
    """Draw with ``draw(ax)`` on a new matplotlib figure (no display needed) and save it as PNG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from concordctl.fileio import write_atomic

    fig, ax = plt.subplots(figsize=size)
    try:
        draw(ax)
        fig.tight_layout()
        write_atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))
    finally:
        plt.close(fig)


def _out_folder(out_dir: Optional[Path], zoo: Path, ids: Optional[str], command: str):
    """The members and the checked output folder (``out_dir``, else ``results/zoo/<layout>/``)."""
    if out_dir is not None:
        _writable(out_dir)
    chosen, layout, team = load_members(zoo, ids, command)
    return chosen, layout, team, _writable(out_dir or Path("results") / "zoo" / layout)


# ----------------------------------------------------------------------------------------- crossplay
@dataclass
class Crossplay:
    layout: str
    ids: list[str]
    episodes: int
    mean: np.ndarray  # [n, n]: row chef 1's member, column chef 2's
    std: np.ndarray
    csv: Optional[Path] = None
    png: Optional[Path] = None

    def to_json(self) -> dict:
        return {"layout": self.layout, "ids": self.ids, "episodes": self.episodes, "mean": self.mean.tolist(),
                "std": self.std.tolist(), "csv": str(self.csv), "png": str(self.png)}


def crossplay_returns(layout: str, team, n: int, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of the sparse return of every ordered pair of the ``n`` members of
    ``team`` over ``episodes`` games each, all in one batch: ``[n, n]`` arrays."""
    from concordctl.teammates.play import play

    first, second = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    members0 = np.repeat(first.reshape(-1), episodes)
    members1 = np.repeat(second.reshape(-1), episodes)
    result = play(layout, team, members0, team, members1, seed=seed)
    returns = result.sparse_return.reshape(n, n, episodes)
    return returns.mean(-1), returns.std(-1)


def crossplay(zoo: Path, ids: Optional[str] = None, episodes: int = 8, seed: int = 0,
              out_dir: Optional[Path] = None, max_games: Optional[int] = None) -> Crossplay:
    """Cross-play the chosen members of ``zoo``; writes ``crossplay.csv`` and ``crossplay.png`` in
    ``out_dir`` (default ``results/zoo/<layout>/``).  ``max_games`` bounds the one batch."""
    chosen, layout, team, out = _out_folder(out_dir, zoo, ids, "crossplay")
    n = len(chosen)
    if max_games is not None and n * n * episodes > max_games:
        raise ConcordError(f"crossplay: {n} members x {n} x --episodes {episodes} is {n * n * episodes:,} games in "
                           f"one batch, more than {max_games:,}; lower --episodes or choose fewer --ids")
    mean, std = crossplay_returns(layout, team, n, episodes, seed)
    res = Crossplay(layout, chosen, episodes, mean, std, out / "crossplay.csv", out / "crossplay.png")
    write_crossplay(res)
    return res


def write_crossplay(res: Crossplay) -> None:
    """The matrix as CSV (3 decimals) and a seaborn heatmap, each written atomically."""
    from concordctl.fileio import write_atomic

    n = len(res.ids)

    def write_csv(tmp: Path) -> None:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["chef_1 \\ chef_2"] + res.ids)
            for i, name in enumerate(res.ids):
                w.writerow([name] + [f"{v:.3f}" for v in res.mean[i]])

    def draw(ax) -> None:
        import seaborn as sns

        sns.heatmap(res.mean, annot=n <= 16, fmt=".0f", cmap="viridis", xticklabels=res.ids, yticklabels=res.ids,
                    ax=ax, cbar_kws={"label": f"mean sparse return ({res.episodes} episodes)"})
        ax.set_xlabel("chef 2")
        ax.set_ylabel("chef 1")
        ax.set_title(f"Cross-play on {res.layout}")

    write_atomic(res.csv, write_csv)
    size = max(4.0, 0.6 * n + 2)
    _save_figure(res.png, draw, (size + 1, size))


# ----------------------------------------------------------------------------------------- diversity
@dataclass
class Diversity:
    layout: str
    ids: list[str]
    episodes: int
    dist: np.ndarray  # [points, actions]: a chef's action distribution in one episode
    who: np.ndarray  # [points]: the member's index in ``ids``
    xy: np.ndarray  # [points, 2]: t-SNE coordinates
    nearest_neighbour_same_member: float
    csv: Optional[Path] = None
    png: Optional[Path] = None

    @property
    def points(self) -> int:
        return int(self.dist.shape[0])

    def to_json(self) -> dict:
        return {"layout": self.layout, "ids": self.ids, "points": self.points,
                "nearest_neighbour_same_member": self.nearest_neighbour_same_member,
                "csv": str(self.csv), "png": str(self.png)}


def nearest_neighbour_same(xy: np.ndarray, who: np.ndarray) -> float:
    """Share of points whose nearest other point belongs to the same member."""
    d = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d, np.inf)
    return float((who[d.argmin(1)] == who).mean())


def diversity_points(layout: str, team, ids: list[str], episodes: int, seed: int) -> Diversity:
    """Self-play ``episodes`` games of each member of ``team``; one point per episode and chef: its
    action distribution, embedded in 2-D by t-SNE (seeded), and the members' separation."""
    from sklearn.manifold import TSNE

    from concordctl.envs.overcooked.engine import ACTION_NAMES
    from concordctl.teammates.play import play

    members = np.repeat(np.arange(len(ids)), episodes)
    result = play(layout, team, members, team, members, seed=seed)
    counts = result.action_counts.reshape(-1, len(ACTION_NAMES)).astype(float)  # [episodes * 2 chefs, 6]
    dist = counts / counts.sum(1, keepdims=True)
    who = np.repeat(members, 2)
    n = dist.shape[0]
    xy = TSNE(n_components=2, perplexity=float(min(30.0, max(2.0, (n - 1) / 3))), init="pca",
              random_state=seed).fit_transform(dist)
    return Diversity(layout, list(ids), episodes, dist, who, xy, nearest_neighbour_same(xy, who))


def diversity(zoo: Path, ids: Optional[str] = None, episodes: int = 8, seed: int = 0,
              out_dir: Optional[Path] = None) -> Diversity:
    """The t-SNE of the chosen members of ``zoo``; writes ``diversity.csv`` and ``diversity.png`` in
    ``out_dir`` (default ``results/zoo/<layout>/``)."""
    chosen, layout, team, out = _out_folder(out_dir, zoo, ids, "diversity")
    res = diversity_points(layout, team, chosen, episodes, seed)
    res.csv, res.png = out / "diversity.csv", out / "diversity.png"
    write_diversity(res)
    return res


def write_diversity(res: Diversity) -> None:
    """The points as CSV (coordinates and action distribution, 4 decimals) and a scatter plot."""
    from concordctl.envs.overcooked.engine import ACTION_NAMES
    from concordctl.fileio import write_atomic

    def write_csv(tmp: Path) -> None:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["id", "episode", "chef", "x", "y"] + [f"p_{a}" for a in ACTION_NAMES])
            for k in range(res.points):
                w.writerow([res.ids[res.who[k]], (k // 2) % res.episodes, k % 2, f"{res.xy[k, 0]:.4f}",
                            f"{res.xy[k, 1]:.4f}"] + [f"{v:.4f}" for v in res.dist[k]])

    def draw(ax) -> None:
        import seaborn as sns

        sns.scatterplot(x=res.xy[:, 0], y=res.xy[:, 1], hue=[res.ids[i] for i in res.who], ax=ax, s=40)
        ax.set_title(f"{res.layout}: t-SNE of per-episode action distributions")
        ax.legend(fontsize=7, loc="best")

    write_atomic(res.csv, write_csv)
    _save_figure(res.png, draw, (7, 5.5))
