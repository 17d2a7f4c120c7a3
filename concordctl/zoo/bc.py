"""Behaviour-cloned proxies of the 2019 human players (Carroll et al. 2019).

The human-human trials (``overcooked-ai 1.1.0`` ``clean_{train,test}_trials``, loaded by
:mod:`concordctl.envs.overcooked.human_data`) become supervised samples: every recorded state is
encoded by the project's engine (``lossless``, 26 channels) from the point of view of each chef, and
labelled with the action that chef took.

**A "proxy per human" is a proxy per worker's games, both seats.** The data carries one
``workerid_num`` per game and no per-seat player id: we cannot tell which of the two chefs the
worker played (nor who the partner was). So a worker's proxy is trained on both seats of every
train game recorded under that worker id (one game per layout in this data), i.e. on the play of
that worker *and* of their partner in those games. The pooled proxy is trained on both seats of
all train games of the layout.

Observations of a game are encoded in one engine batch whose horizon is the game's length, so the
lossless encoding's "episode ends soon" channel (25) marks the game's last steps exactly as the
engine marks the last steps of an episode of that length (the recorded games cover the whole
episode: ``time_left`` runs down to -1).

Held-out statistics always use the whole *test* split of the layout (other workers' games).
About half of the recorded actions are STAY and when a human pauses is hardly predictable from
the state, so greedy accuracy stays near the "always STAY" baseline (sometimes below it) while the
cross-entropy is far better than the baseline's; both are stored.
"""

from __future__ import annotations

import copy
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.envs.overcooked import human_data as hd
from concordctl.errors import ConcordError
from concordctl.envs.overcooked.engine import STAY
from concordctl.teammates.play import CARROLL_RULES, PlayRules
from concordctl.teammates.policies import N_ACTIONS, MLPPolicy, to_arrays
from concordctl.teammates.store import PolicyRecord

__all__ = [
    "BUDGETS",
    "DATA_SOURCE",
    "HumanDataset",
    "build_bc_proxies",
    "evaluate",
    "history_baseline",
    "human_dataset",
    "majority_baseline",
    "train_bc",
]

DATA_SOURCE = "overcooked-ai 1.1.0 clean_train_trials"
ENCODING = "lossless"

#: training budgets of :func:`build_bc_proxies`. ``epochs`` is the most passes over the data;
#: training stops after ``patience`` epochs without a better validation loss and keeps the best
#: weights. ``chunk`` is the length (timesteps) of the contiguous blocks the validation split holds
#: out, so near-duplicate neighbouring states do not sit on both sides of the split.
#: ``temperature`` divides the logits of the stored policy (folded into the last layer).
BUDGETS: dict[str, dict[str, Any]] = {
    "quick": {"epochs": 30, "patience": 5, "hidden": (128, 128), "lr": 1e-3, "batch_size": 256,
              "val_fraction": 0.1, "chunk": 50, "temperature": 1.0},
    "default": {"epochs": 100, "patience": 15, "hidden": (256, 256), "lr": 1e-3, "batch_size": 256,
                "val_fraction": 0.1, "chunk": 50, "temperature": 1.0},
    "paper": {"epochs": 300, "patience": 40, "hidden": (256, 256), "lr": 1e-3, "batch_size": 256,
              "val_fraction": 0.1, "chunk": 50, "temperature": 1.0},
}

_CE_FLOOR = 1e-8


def _check_layout(layout: str) -> None:
    if layout not in hd.HUMAN_LAYOUTS:
        raise ConcordError(f"no human data for layout {layout!r}; allowed: {', '.join(hd.HUMAN_LAYOUTS)}")


# --------------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------------


@dataclass
class HumanDataset:
    """Per-chef samples of the recorded games of one layout and split.

    Sample order: game by game (file order), within a game timestep by timestep, and within a
    timestep seat 0 then seat 1.
    """

    layout: str
    split: str
    obs: np.ndarray  # [n, W, H, 26] uint8, the acting chef's lossless view
    actions: np.ndarray  # [n] int64, 0..5 (N, S, E, W, STAY, INTERACT)
    worker: np.ndarray  # [n] int64, the game's workerid_num
    seat: np.ndarray  # [n] int64, 0 or 1
    game: np.ndarray  # [n] int64, index into ``games``
    timestep: np.ndarray  # [n] int64, timestep within the game
    games: list[tuple[int, str]]  # (worker, run) of each game

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def workers(self) -> list[int]:
        return sorted({int(w) for w in np.unique(self.worker)})

    def subset(self, mask: np.ndarray) -> HumanDataset:
        mask = np.asarray(mask)
        return HumanDataset(self.layout, self.split, self.obs[mask], self.actions[mask], self.worker[mask],
                            self.seat[mask], self.game[mask], self.timestep[mask], self.games)


def human_dataset(layout: str, split: str, cook_time_cap: int = hd.COOK_TIME, *,
                  games: Sequence[hd.HumanGame] | None = None) -> HumanDataset:
    """Both seats of every recorded state of ``split`` on ``layout``, encoded by the engine.

    ``games`` (optional) replaces the loaded games, e.g. a slice of them.
    """
    _check_layout(layout)
    if split not in hd.SPLITS:
        raise ConcordError(f"unknown human-data split {split!r}; allowed: {', '.join(hd.SPLITS)}")
    if games is None:
        games = hd.load_games(split, layout, cook_time_cap)
    games = list(games)
    if not games:
        raise ConcordError(f"no recorded games of layout {layout!r} in split {split!r}")
    obs, actions, worker, seat, game_ix, tstep = [], [], [], [], [], []
    for g_ix, g in enumerate(games):
        if g.layout != layout:
            raise ConcordError(f"game {g.run}/worker {g.worker} is on {g.layout!r}, not {layout!r}")
        T = len(g)
        # horizon = game length: the last steps get the "ends soon" channel as in a T-step episode
        horizon = max(T, max(int(s["timestep"]) for s in g.states) + 1)
        env = OvercookedVecEnv(layout, num_envs=T, horizon=horizon, obs=None, auto_reset=False)
        env.set_state_dicts(g.states)
        enc = env.encode(ENCODING)  # [T, 2, W, H, 26]
        obs.append(enc.reshape(T * 2, *enc.shape[2:]))
        actions.append(np.asarray(g.actions, dtype=np.int64).reshape(T * 2))
        worker.append(np.full(T * 2, g.worker, dtype=np.int64))
        seat.append(np.tile(np.arange(2, dtype=np.int64), T))
        game_ix.append(np.full(T * 2, g_ix, dtype=np.int64))
        tstep.append(np.repeat(np.arange(T, dtype=np.int64), 2))
    return HumanDataset(layout, split, np.concatenate(obs).astype(np.uint8, copy=False), np.concatenate(actions),
                        np.concatenate(worker), np.concatenate(seat), np.concatenate(game_ix),
                        np.concatenate(tstep), [(int(g.worker), str(g.run)) for g in games])


def chunk_groups(data: HumanDataset, chunk: int) -> np.ndarray:
    """Group ids for :func:`train_bc`'s validation split: contiguous ``chunk``-step blocks of a game."""
    n_blocks = int(data.timestep.max()) // int(chunk) + 1 if len(data) else 1
    return data.game * n_blocks + data.timestep // int(chunk)


# --------------------------------------------------------------------------------------------
# training and evaluation
# --------------------------------------------------------------------------------------------


def _as_float(obs: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))


def _validation_mask(n: int, val_fraction: float, seed: int, groups: np.ndarray | None) -> np.ndarray:
    rng = np.random.default_rng([seed, 0x6263])  # independent of the torch streams
    val = np.zeros(n, dtype=bool)
    if val_fraction <= 0 or n < 2:
        return val
    if groups is None:
        k = min(n - 1, max(1, round(val_fraction * n)))
        val[rng.permutation(n)[:k]] = True
        return val
    groups = np.asarray(groups)
    if groups.shape != (n,):
        raise ConcordError(f"groups must have one entry per sample ({n}), got shape {groups.shape}")
    uniq = np.unique(groups)
    if uniq.size < 2:
        raise ConcordError("a validation split by groups needs at least two groups")
    k = min(uniq.size - 1, max(1, round(val_fraction * uniq.size)))
    val[np.isin(groups, rng.permutation(uniq)[:k])] = True
    return val


@torch.no_grad()
def _mean_ce(net: nn.Module, x: torch.Tensor, y: torch.Tensor, batch: int = 8192) -> float:
    total = 0.0
    for i in range(0, x.shape[0], batch):
        total += float(nn.functional.cross_entropy(net(x[i:i + batch]), y[i:i + batch], reduction="sum"))
    return total / max(int(x.shape[0]), 1)


def train_bc(obs: np.ndarray, actions: np.ndarray, *, epochs: int, hidden: Sequence[int] = (64, 64),
             lr: float = 1e-3, batch_size: int = 256, val_fraction: float = 0.1, seed: int = 0,
             progress: Callable[[int, float, float | None], Any] | None = None,
             groups: np.ndarray | None = None, patience: int | None = None,
             activation: str = "tanh", init: MLPPolicy | None = None,
             val_mask: np.ndarray | None = None) -> tuple[MLPPolicy, dict]:
    """Behaviour cloning: cross-entropy, Adam, on ``obs`` (uint8 ``[n, W, H, C]``, used as float32).

    ``val_fraction`` of the samples (or, with ``groups``, of the groups: samples sharing a group id
    stay together) is held out, chosen by ``seed``; the weights of the epoch with the best
    validation loss are kept. ``patience`` (optional) stops after that many epochs without
    improvement. With ``val_fraction=0`` the last epoch's weights are kept. ``val_mask`` (optional,
    one bool a sample) names the held-out samples instead of drawing them.

    ``init`` (optional) starts from a copy of that network's weights (its architecture must be the
    one ``obs`` and ``hidden`` give) instead of fresh ones: fine-tuning. Its validation loss is
    the one to beat, so with nothing better to learn the copy is returned unchanged (best_epoch 0).

    Deterministic for a seed: the initial weights come from ``torch.manual_seed(seed)`` (inside a
    forked RNG, so the caller's global torch stream is left as it was) and the minibatch order from
    a seeded ``torch.Generator``.  ``progress(epoch, train_loss, val_loss)`` is called after each
    epoch (``val_loss`` None without a validation split).

    Returns ``(net, history)``; history holds per-epoch ``train_loss``/``val_loss`` lists,
    ``best_epoch`` (1-based; 0 = the initial weights), ``best_val_loss``, ``steps`` (gradient steps
    that produced the kept weights), ``steps_run`` (all gradient steps), ``epochs_run``,
    ``train_samples``, ``val_samples`` and ``seconds``.
    """
    obs = np.asarray(obs)
    actions = np.asarray(actions, dtype=np.int64).reshape(-1)
    if obs.ndim < 2 or obs.shape[0] != actions.shape[0]:
        raise ConcordError(f"obs {obs.shape} and actions {actions.shape} must have one row per sample")
    if actions.size == 0:
        raise ConcordError("no samples to train on")
    if actions.min() < 0 or actions.max() >= N_ACTIONS:
        raise ConcordError(f"actions must be in 0..{N_ACTIONS - 1}")
    if int(epochs) < 0 or int(batch_size) < 1 or not (0 <= float(val_fraction) < 1):
        raise ConcordError("need epochs >= 0, batch_size >= 1 and 0 <= val_fraction < 1")
    t0 = time.perf_counter()
    n = actions.shape[0]
    if val_mask is None:
        val = _validation_mask(n, float(val_fraction), int(seed), groups)
    else:
        val = np.asarray(val_mask, dtype=bool)
        if val.shape != (n,):
            raise ConcordError(f"val_mask must have one entry per sample ({n}), got shape {val.shape}")
    x_all = _as_float(obs)
    y_all = torch.from_numpy(actions)
    tr_idx = torch.from_numpy(np.flatnonzero(~val))
    va_idx = torch.from_numpy(np.flatnonzero(val))
    x_tr, y_tr = x_all[tr_idx], y_all[tr_idx]
    x_va, y_va = x_all[va_idx], y_all[va_idx]
    del x_all

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        net = MLPPolicy(tuple(obs.shape[1:]), tuple(hidden), activation)
    if init is not None:
        if init.architecture() != net.architecture():
            raise ConcordError(f"fine-tuning needs the same architecture: {init.architecture()} "
                               f"against {net.architecture()}")
        net.load_state_dict(copy.deepcopy(init.state_dict()))
    gen = torch.Generator().manual_seed(int(seed))
    opt = torch.optim.Adam(net.parameters(), lr=float(lr))
    has_val = va_idx.numel() > 0
    history: dict[str, Any] = {"train_loss": [], "val_loss": [], "train_samples": int(tr_idx.numel()),
                               "val_samples": int(va_idx.numel())}
    best_state = copy.deepcopy(net.state_dict())
    best_val = _mean_ce(net, x_va, y_va) if has_val else math.inf
    best_epoch, best_steps, steps, since_best = 0, 0, 0, 0
    m = int(tr_idx.numel())
    for epoch in range(1, int(epochs) + 1):
        net.train()
        perm = torch.randperm(m, generator=gen)
        total = 0.0
        for i in range(0, m, int(batch_size)):
            b = perm[i:i + int(batch_size)]
            loss = nn.functional.cross_entropy(net(x_tr[b]), y_tr[b])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            steps += 1
            total += float(loss.detach()) * b.numel()
        net.eval()
        train_loss = total / max(m, 1)
        val_loss = _mean_ce(net, x_va, y_va) if has_val else None
        history["train_loss"].append(train_loss)
        history["val_loss"].append(val_loss)
        if progress is not None:
            progress(epoch, train_loss, val_loss)
        if not has_val or val_loss < best_val:
            best_val = val_loss if has_val else math.nan
            best_state = copy.deepcopy(net.state_dict())
            best_epoch, best_steps, since_best = epoch, steps, 0
        else:
            since_best += 1
            if patience is not None and since_best >= int(patience):
                break
    net.load_state_dict(best_state)
    net.eval()
    history.update(best_epoch=best_epoch, best_val_loss=float(best_val), steps=best_steps, steps_run=steps,
                   epochs_run=len(history["train_loss"]), seconds=time.perf_counter() - t0)
    return net, history


@torch.no_grad()
def evaluate(net: nn.Module, obs: np.ndarray, actions: np.ndarray, batch: int = 8192) -> dict:
    """Greedy (argmax) accuracy and mean cross-entropy (nats) of ``net`` on the samples, STAY
    included; and the same among the moves (``*_no_stay``: the samples whose action is not STAY,
    predicted from the distribution with STAY removed and the rest renormalised, i.e. as a proxy
    with the ``no_waits`` rule plays)."""
    actions = np.asarray(actions, dtype=np.int64).reshape(-1)
    n = int(actions.shape[0])
    if n == 0:
        return {"accuracy": math.nan, "cross_entropy": math.nan, "n": 0, "accuracy_no_stay": math.nan,
                "cross_entropy_no_stay": math.nan, "n_no_stay": 0}
    was_training = net.training
    net.eval()
    correct, ce, correct_ns, ce_ns, n_ns = 0, 0.0, 0, 0.0, 0
    for i in range(0, n, batch):
        logits = net(_as_float(obs[i:i + batch]))
        y = torch.from_numpy(actions[i:i + batch])
        correct += int((logits.argmax(-1) == y).sum())
        ce += float(nn.functional.cross_entropy(logits, y, reduction="sum"))
        moved = y != STAY
        if moved.any():
            lg = logits[moved].clone()
            lg[:, STAY] = -torch.inf
            correct_ns += int((lg.argmax(-1) == y[moved]).sum())
            ce_ns += float(-torch.log_softmax(lg, -1).gather(1, y[moved, None]).sum())
            n_ns += int(moved.sum())
    net.train(was_training)
    return {"accuracy": correct / n, "cross_entropy": ce / n, "n": n,
            "accuracy_no_stay": correct_ns / n_ns if n_ns else math.nan,
            "cross_entropy_no_stay": ce_ns / n_ns if n_ns else math.nan, "n_no_stay": n_ns}


def majority_baseline(train_actions: np.ndarray, test_actions: np.ndarray) -> dict:
    """Always the train split's most frequent action; cross-entropy of its empirical distribution."""
    train_actions = np.asarray(train_actions, dtype=np.int64).reshape(-1)
    test_actions = np.asarray(test_actions, dtype=np.int64).reshape(-1)
    if train_actions.size == 0:
        raise ConcordError("majority baseline needs training actions")
    counts = np.bincount(train_actions, minlength=N_ACTIONS).astype(np.float64)
    p = np.maximum(counts / counts.sum(), _CE_FLOOR)
    action = int(np.argmax(counts))
    # among the moves: the commonest action other than STAY, on the samples that are not STAY
    c_ns = counts.copy()
    c_ns[STAY] = 0
    p_ns = np.maximum(c_ns / max(c_ns.sum(), 1), _CE_FLOOR)
    action_ns = int(np.argmax(c_ns))
    moved = test_actions[test_actions != STAY]
    if test_actions.size == 0:
        return {"action": action, "accuracy": math.nan, "cross_entropy": math.nan, "action_no_stay": action_ns,
                "accuracy_no_stay": math.nan, "cross_entropy_no_stay": math.nan}
    return {"action": action, "accuracy": float(np.mean(test_actions == action)),
            "cross_entropy": float(-np.mean(np.log(p[test_actions]))), "action_no_stay": action_ns,
            "accuracy_no_stay": float(np.mean(moved == action_ns)) if moved.size else math.nan,
            "cross_entropy_no_stay": float(-np.mean(np.log(p_ns[moved]))) if moved.size else math.nan}


def _histories(data: HumanDataset, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Every sample's ``k`` previous actions of the same chef in the same game (``-1`` before the
    game's first step) ``[n, k]``, and its action ``[n]``, in the dataset's order."""
    hist = np.full((len(data), k), -1, dtype=np.int64)
    order = np.lexsort((data.timestep, data.seat, data.game))  # each chef's samples in time order
    g, s, a = data.game[order], data.seat[order], data.actions[order]
    for j in range(1, k + 1):
        same_chef = (g[j:] == g[:-j]) & (s[j:] == s[:-j])
        hist[order[j:], k - j] = np.where(same_chef, a[:-j], -1)
    return hist, np.asarray(data.actions, dtype=np.int64)


def history_baseline(train: HumanDataset, test: HumanDataset, k: int) -> dict:
    """Greedy accuracy on ``test`` of predicting each action from the chef's own last ``k`` actions
    alone: the commonest action after those ``k`` in ``train`` (the train split's commonest action
    for a history it never saw, and for ties the lowest action index). An upper bound of sorts on
    what the recent past tells about when a person pauses (docs/zoo.md)."""
    if k < 1:
        raise ConcordError(f"history length must be at least 1, got {k}")
    h_tr, y_tr = _histories(train, k)
    h_te, y_te = _histories(test, k)
    if y_tr.size == 0 or y_te.size == 0:
        raise ConcordError("the history baseline needs train and test samples")
    counts: dict[tuple, np.ndarray] = {}
    for h, y in zip(map(tuple, h_tr.tolist()), y_tr.tolist()):
        counts.setdefault(h, np.zeros(N_ACTIONS, dtype=np.int64))[y] += 1
    fallback = int(np.argmax(np.bincount(y_tr, minlength=N_ACTIONS)))
    best = {h: int(np.argmax(c)) for h, c in counts.items()}
    pred = np.array([best.get(h, fallback) for h in map(tuple, h_te.tolist())], dtype=np.int64)
    return {"k": k, "accuracy": float(np.mean(pred == y_te)), "n": int(y_te.size)}


def with_temperature(net: MLPPolicy, temperature: float) -> MLPPolicy:
    """A copy of ``net`` whose logits are divided by ``temperature`` (folded into the head)."""
    if not temperature > 0:
        raise ConcordError(f"temperature must be positive, got {temperature}")
    out = copy.deepcopy(net)
    if temperature != 1.0:
        with torch.no_grad():
            out.head.weight.div_(float(temperature))
            out.head.bias.div_(float(temperature))
    return out.eval()


# --------------------------------------------------------------------------------------------
# proxies
# --------------------------------------------------------------------------------------------


def _budget(budget: str | dict) -> tuple[str, dict]:
    if isinstance(budget, dict):  # a custom budget (experiments); recorded as "custom"
        cfg = {**BUDGETS["quick"], **budget}
        return "custom", cfg
    if not isinstance(budget, str) or budget not in BUDGETS:
        raise ConcordError(f"unknown BC budget {budget!r}; allowed: {', '.join(BUDGETS)}")
    return budget, dict(BUDGETS[budget])


#: Carroll et al. 2019's published numbers (human_aware_rl's committed results; FACTS.md 1.5), per
#: layout: BC held-out accuracy and cross-entropy (STAY included), BC_train + H_proxy sparse return
#: per 400-step game in each seat order (BC_train first, then H_proxy first), H_proxy with itself,
#: and the human-human games of the data.
CARROLL: dict[str, dict[str, Any]] = {
    "cramped_room": {"accuracy": 0.621, "cross_entropy": 1.117, "bc_train_h_proxy": [103.5, 110.0],
                     "h_proxy_self_play": 115.0, "human_human": 97.5},
    "asymmetric_advantages": {"accuracy": 0.495, "cross_entropy": 1.176, "bc_train_h_proxy": [136.5, 137.5],
                              "h_proxy_self_play": 140.5, "human_human": 158.3},
    "coordination_ring": {"accuracy": 0.477, "cross_entropy": 1.393, "bc_train_h_proxy": [59.0, 70.0],
                          "h_proxy_self_play": 67.0, "human_human": 84.6},
    "forced_coordination": {"accuracy": 0.603, "cross_entropy": 1.130, "bc_train_h_proxy": [20.5, 31.0],
                            "h_proxy_self_play": 30.0, "human_human": 94.0},
    "counter_circuit": {"accuracy": 0.456, "cross_entropy": 1.404, "bc_train_h_proxy": [38.0, 44.0],
                        "h_proxy_self_play": 47.5, "human_human": 66.7},
}

#: how far from Carroll's numbers a layout may be and still meet the targets of issue #24
TARGETS = {"accuracy_margin": 0.02, "return_fraction": 0.9}


def human_human_return(games: Sequence[hd.HumanGame], horizon: int = 400) -> dict:
    """The recorded games' sparse return (the data's reward x 4, as our engine pays a soup), per
    game and per ``horizon`` steps (a game's total x ``horizon`` / its length: the recorded games
    are about three 400-step episodes long)."""
    games = list(games)
    if not games:
        raise ConcordError("no recorded games to measure the human-human return of")
    total = np.array([float(np.sum(g.rewards)) * hd.REWARD_FACTOR for g in games])
    length = np.array([len(g) for g in games], dtype=np.float64)
    per = total * horizon / length
    return {"games": len(games), "mean_length": float(length.mean()), "per_game": float(total.mean()),
            "per_horizon": float(per.mean()), "per_horizon_stderr": float(per.std(ddof=1) / math.sqrt(len(per)))
            if len(per) > 1 else math.nan, "horizon": horizon}


def _ret(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=np.float64)
    return {"mean": float(x.mean()), "std": float(x.std()),
            "stderr": float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else math.nan, "episodes": int(x.size)}


def pair_returns(layout: str, bc_train: PolicyRecord, h_proxy: PolicyRecord, episodes: int = 100, seed: int = 0,
                 horizon: int = 400) -> dict:
    """Carroll's pairing: the train-split BC with the held-out-split BC, ``episodes`` games in each
    seat order (and the h-proxy with itself), each member with the play rules of its record;
    sampled actions, one batch per pairing. Deterministic for a seed."""
    from concordctl.teammates.play import Team, play

    if int(episodes) < 1:
        raise ConcordError(f"pair returns need at least one episode, got {episodes}")
    team = Team.from_records([bc_train, h_proxy])
    zeros, ones = np.zeros(int(episodes), dtype=np.int64), np.ones(int(episodes), dtype=np.int64)
    first = play(layout, team, zeros, team, ones, horizon=horizon, seed=seed).sparse_return
    second = play(layout, team, ones, team, zeros, horizon=horizon, seed=seed + 1).sparse_return
    own = play(layout, team, ones, team, ones, horizon=horizon, seed=seed + 2).sparse_return
    return {"bc_train": bc_train.id, "h_proxy": h_proxy.id, "horizon": int(horizon),
            "bc_train_first": _ret(first), "h_proxy_first": _ret(second),
            "mean_of_orders": float((first.mean() + second.mean()) / 2), "h_proxy_self_play": _ret(own)}


def targets_met(layout: str, heldout: dict, pairs: dict) -> dict:
    """Issue #24's targets against Carroll's numbers: held-out cross-entropy at most theirs, accuracy
    at least theirs - 0.02, the mean of the two seat orders' BC_train + H_proxy return at least 90%
    of theirs."""
    ref = CARROLL[layout]
    return {"cross_entropy": bool(heldout["cross_entropy"] <= ref["cross_entropy"]),
            "accuracy": bool(heldout["accuracy"] >= ref["accuracy"] - TARGETS["accuracy_margin"]),
            "pair_return": bool(pairs["mean_of_orders"] >= TARGETS["return_fraction"]
                                * float(np.mean(ref["bc_train_h_proxy"])))}


# how ``worker_groups`` summarises a worker's game: its share of STAY, or of moves one way round
WORKER_GROUPINGS = ("stay_share", "rotation")


def rotation_share(data: HumanDataset, worker: int) -> float:
    """How one-way round the layout a worker's game goes: of the chefs' moves that turn them about
    the grid's centre (the sign of (position - centre) x step, positions from each sample's own-chef
    channel), the share that go the seat's main way round, pooled over both seats. 0.5: as often
    either way; 1: always one way. On coordination_ring, whose floor is a ring about its centre,
    it tells the games that keep one direction (0.94-0.99) from those that go either way (0.5).
    0.5 for a game with no such moves."""
    mask = data.worker == worker
    obs = data.obs[mask]
    w, h = obs.shape[1], obs.shape[2]
    flat = obs[..., 0].reshape(len(obs), w * h).argmax(axis=1)
    pos = np.stack([flat // h, flat % h], axis=1).astype(float)
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    game, seat_of, timestep = data.game[mask], data.seat[mask], data.timestep[mask]
    one_way = moves = 0
    for g in np.unique(game):
        for seat in (0, 1):
            sel = (game == g) & (seat_of == seat)
            p = pos[sel][np.argsort(timestep[sel], kind="stable")]
            r, d = p[:-1] - centre, np.diff(p, axis=0)
            cross = r[:, 0] * d[:, 1] - r[:, 1] * d[:, 0]
            pos_n, neg_n = int((cross > 0).sum()), int((cross < 0).sum())
            one_way += max(pos_n, neg_n)
            moves += pos_n + neg_n
    return one_way / moves if moves else 0.5


def worker_groups(data: HumanDataset, n_groups: int, by: str = "stay_share") -> list[list[int]]:
    """The workers of ``data`` in ``n_groups`` groups of alike play, for proxy sets of real people.

    A worker's game (both seats) is summarised by one number, ``by``:

    - ``stay_share``: how often the people in it paused, the number that differs most between games
      (0.31-0.75 on coordination_ring, docs/zoo.md) and that sets the pace of play;
    - ``rotation``: :func:`rotation_share`, how much the chefs keep to one way round the layout, a
      convention a partner has to match on a ring (docs/zoo.md measures both on coordination_ring).

    Workers are ordered by that number (then by id), and the order is cut into ``n_groups``
    contiguous runs as equal in size as possible (the first ones one worker larger), so each group
    pools workers who play alike and the groups get about the same amount of data. Deterministic:
    the same data gives the same groups.
    """
    workers = data.workers
    if by not in WORKER_GROUPINGS:
        raise ConcordError(f"worker grouping {by!r}: allowed values are {', '.join(WORKER_GROUPINGS)}")
    if not 1 <= int(n_groups) <= len(workers):
        raise ConcordError(f"{data.layout}: {n_groups} worker groups asked, the {data.split} split has "
                           f"{len(workers)} workers; allowed: 1 to {len(workers)}")
    if by == "rotation":
        share = {w: rotation_share(data, w) for w in workers}
    else:
        share = {w: float(np.mean(data.actions[data.worker == w] == STAY)) for w in workers}
    order = sorted(workers, key=lambda w: (share[w], w))
    sizes = [len(order) // n_groups + (1 if k < len(order) % n_groups else 0) for k in range(n_groups)]
    out, i = [], 0
    for size in sizes:
        out.append(sorted(order[i:i + size]))
        i += size
    return out


# the documented order of a build's proxies: workers, groups (fresh, then fine-tuned), pooled, h-proxy
_PROXY_ORDER = {"bc-w": 0, "bc-g": 1, "bc-gp": 2, "bc-pooled": 3, "h-proxy": 4}


def _proxy_rank(rec: PolicyRecord) -> int:
    kind = re.match(r"bc-w|bc-gp|bc-g|bc-pooled|h-proxy", rec.id.split("/")[1])  # bc-gp before its prefix bc-g
    if kind is None:
        raise ConcordError(f"not a BC proxy id: {rec.id}")
    return _PROXY_ORDER[kind.group()]


def build_bc_proxies(layout: str, budget: str = "quick", seed: int = 0,
                     progress: Callable[[str, int, float, float | None], Any] | None = None,
                     workers: bool = True, self_play_episodes: int = 16,
                     rules: PlayRules | None = CARROLL_RULES, h_proxy: bool = True,
                     pair_episodes: int = 100, groups: int = 0,
                     group_by: str = "stay_share") -> list[PolicyRecord]:
    """BC proxies of the human players of ``layout``: one per train worker, a pooled one, and (with
    ``h_proxy``) Carroll's held-out proxy.

    Ids ``{layout}/bc-w{worker}/final``, ``{layout}/bc-pooled/final`` (the train-split BC: every
    train game, both seats) and ``{layout}/h-proxy/final`` (the same training on the test split).
    Each record's stats hold the held-out metrics (on the whole test split; the h-proxy's on the
    whole train split) with the majority baseline of the proxy's own training actions, and
    ``self_play_episodes`` sampled self-play episodes.  Every proxy plays with ``rules`` (recorded
    as ``provenance["play"]``; default Carroll's no-waits and unblock-after-3; None: no rules).
    The h-proxy's stats also hold ``carroll_protocol``: :func:`pair_returns` of the pooled proxy
    with the h-proxy over ``pair_episodes`` games per seat order, the human-human return of the
    data, Carroll's numbers and whether the targets are met.  ``progress(proxy_name, epoch,
    train_loss, val_loss)`` follows the training.  ``workers=False`` leaves out the per-worker proxies.
    ``groups`` (> 0) adds that many proxies of groups of alike train workers (:func:`worker_groups`,
    alike by ``group_by``),
    before the pooled one, each in two versions: ``{layout}/bc-g{k}/final``, trained from fresh
    weights on its group's games alone, and ``{layout}/bc-gp{k}/final``, the pooled proxy fine-tuned
    on its group's games (the pooled proxy's weights as the start, validated on the group's samples
    the pooled proxy held out, so it stays the pooled proxy where the group's games teach nothing
    more). Both are proxy sets of a stream of real people; a group's two games are little to learn
    a layout's play from (docs/zoo.md).
    """
    _check_layout(layout)
    budget_name, cfg = _budget(budget)
    rules = rules or PlayRules()
    from concordctl.teammates.play import Team, self_play

    train_games = hd.load_games("train", layout)
    test_games = hd.load_games("test", layout)
    train = human_dataset(layout, "train", games=train_games)
    test = human_dataset(layout, "test", games=test_games)
    splits = {"train": (train, chunk_groups(train, cfg["chunk"]), test),
              "test": (test, chunk_groups(test, cfg["chunk"]), train)}
    jobs: list[tuple[str, str, list[int], np.ndarray]] = []
    if workers:
        for w in train.workers:
            jobs.append((f"bc-w{w}", "train", [w], train.worker == w))
    grouping = worker_groups(train, groups, group_by) if groups else []
    for k, ws in enumerate(grouping):
        jobs.append((f"bc-g{k}", "train", ws, np.isin(train.worker, ws)))
    jobs.append(("bc-pooled", "train", train.workers, np.ones(len(train), dtype=bool)))
    # the fine-tuned group proxies start from the pooled one, so they train after it (and are
    # listed with the other group proxies, before it)
    for k, ws in enumerate(grouping):
        jobs.append((f"bc-gp{k}", "train", ws, np.isin(train.worker, ws)))
    if h_proxy:
        jobs.append(("h-proxy", "test", test.workers, np.ones(len(test), dtype=bool)))
    # the samples the pooled proxy held out: a fine-tuned proxy's validation, unseen by its start
    pooled_val = _validation_mask(len(train), float(cfg["val_fraction"]), int(seed), splits["train"][1])

    records, nets, steps = [], {}, {}
    for name, split, job_workers, mask in jobs:
        data, groups, other = splits[split]
        cb = None if progress is None else (lambda e, tl, vl, _n=name: progress(_n, e, tl, vl))
        tune = {}
        if name.startswith("bc-gp"):
            tune = {"init": nets["bc-pooled"], "val_mask": pooled_val[mask]}
            if not tune["val_mask"].any():  # too few blocks held out to reach this group
                tune["val_mask"] = _validation_mask(int(mask.sum()), float(cfg["val_fraction"]), int(seed),
                                                    groups[mask])
        net, hist = train_bc(data.obs[mask], data.actions[mask], epochs=cfg["epochs"], hidden=cfg["hidden"],
                             lr=cfg["lr"], batch_size=cfg["batch_size"], val_fraction=cfg["val_fraction"],
                             seed=seed, progress=cb, groups=groups[mask], patience=cfg.get("patience"), **tune)
        nets[name] = net
        # the gradient steps behind the weights: a fine-tuned proxy's include its start's
        steps[name] = int(hist["steps"]) + (steps["bc-pooled"] if tune else 0)
        net = with_temperature(net, float(cfg.get("temperature", 1.0)))
        held = evaluate(net, other.obs, other.actions)
        base = majority_baseline(data.actions[mask], other.actions)
        sp = self_play(layout, Team([net], [ENCODING], [rules]), 0, episodes=self_play_episodes, seed=seed).stats()
        games = sorted({int(g) for g in np.unique(data.game[mask])})
        provenance = {
            "kind": "bc", "layout": layout, "seed": int(seed), "checkpoint": "final",
            "training_steps": steps[name],
            "data": {"source": DATA_SOURCE.replace("clean_train", f"clean_{split}"), "split": split,
                     "workers": [int(w) for w in job_workers], "samples": int(mask.sum()), "seats": "both",
                     "runs": [data.games[g][1] for g in games]},
            "budget": budget_name,
            "training": {"epochs_run": hist["epochs_run"], "best_epoch": hist["best_epoch"],
                         "steps_run": hist["steps_run"], "val_samples": hist["val_samples"],
                         "best_val_loss": hist["best_val_loss"], "hidden": list(cfg["hidden"]),
                         "lr": cfg["lr"], "batch_size": cfg["batch_size"],
                         "temperature": float(cfg.get("temperature", 1.0))},
            "play": rules.to_dict(),
        }
        if name.startswith("bc-g"):
            k = int(name.removeprefix("bc-gp").removeprefix("bc-g"))
            provenance["data"]["grouping"] = {"by": group_by, "groups": grouping, "group": k}
            if tune:
                provenance["training"]["init"] = f"{layout}/bc-pooled/final"
                provenance["training"]["validation"] = ("the group's samples the pooled proxy held out"
                                                        if pooled_val[mask].any() else "blocks of the group's games")
        stats = {"heldout": {"split": other.split, "samples": held["n"], "accuracy": held["accuracy"],
                             "cross_entropy": held["cross_entropy"], "majority_accuracy": base["accuracy"],
                             "majority_cross_entropy": base["cross_entropy"],
                             "samples_no_stay": held["n_no_stay"], "accuracy_no_stay": held["accuracy_no_stay"],
                             "cross_entropy_no_stay": held["cross_entropy_no_stay"],
                             "majority_accuracy_no_stay": base["accuracy_no_stay"],
                             "majority_cross_entropy_no_stay": base["cross_entropy_no_stay"]},
                 **sp}
        rec = PolicyRecord(id=f"{layout}/{name}/final", architecture=net.architecture(), encoding=ENCODING,
                           params=to_arrays(net), provenance=provenance, stats=stats)
        rec.validate()
        records.append(rec)
    records = sorted(records, key=_proxy_rank)  # stable: each kind keeps its order
    if h_proxy:
        pooled, hp = records[-2], records[-1]
        pairs = pair_returns(layout, pooled, hp, episodes=pair_episodes, seed=seed)
        hp.stats["carroll_protocol"] = {
            "bc_train_heldout": pooled.stats["heldout"], "pairs": pairs,
            "human_human": {"train": human_human_return(train_games), "test": human_human_return(test_games)},
            "carroll": CARROLL[layout], "targets": targets_met(layout, pooled.stats["heldout"], pairs)}
        hp.validate()
    return records
