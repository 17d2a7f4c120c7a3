"""Behaviour-cloned proxies of the people recorded by ``play serve`` (``zoo build --bc-from``).

The recorded games are encoded by the engine as the 2019 trials are (:mod:`concordctl.zoo.bc`: the
26-channel lossless view of the acting chef; an episode of the game's horizon, so the "ends soon"
channel marks its last steps) and cloned with the same training code (:func:`concordctl.zoo.bc.
train_bc`, the same budgets and temperature). Only seats a person played become samples: an AI
partner's actions are never cloned. Unlike the 2019 data, every seat has its participant id, so a
proxy per person really is one person's play.

Grouping (``--bc-group``):

* ``participant``: one proxy per participant (their seats of every game), ids
  ``<layout>/bc-<participant>/final``;
* ``pair``: one proxy per pair of people who played together (both seats of their human + human
  games), ids ``<layout>/bc-<p1>+<p2>/final``;

and always a pooled proxy of every human seat, ``<layout>/bc-play-pooled/final``.
"""

from __future__ import annotations

import json
from typing import Any, Callable, Sequence

import numpy as np

from concordctl.envs.overcooked import OvercookedVecEnv
from concordctl.errors import ConcordError
from concordctl.zoo import bc
from concordctl.teammates.store import PolicyRecord, TrajectorySet

__all__ = ["GROUPS", "play_samples", "build_play_proxies"]

GROUPS = ("participant", "pair")


def play_samples(sets: Sequence[TrajectorySet], layout: str) -> dict[str, Any]:
    """Every human seat's samples of the recorded games: ``obs [n, W, H, 26]``, ``actions [n]``,
    ``participant [n]``, ``pair [n]`` (the game's two people, '' in games with an AI), ``game [n]``
    (index into ``sets``) and ``timestep [n]``."""
    obs, actions, who, pair, game, tstep = [], [], [], [], [], []
    for g, ts in enumerate(sets):
        prov = ts.provenance
        if prov.get("kind") != "play":
            raise ConcordError(f"trajectory set {ts.id}: kind {prov.get('kind')!r} is not a recorded browser game "
                               "(`concordctl play serve`); the 2019 trials are cloned with --bc-human")
        if prov.get("layout") != layout:
            raise ConcordError(f"trajectory set {ts.id}: recorded on {prov.get('layout')!r}, not {layout!r} (--layout)")
        T = int(np.asarray(ts.arrays["actions"]).shape[0])
        if T == 0:
            continue
        states = [json.loads(s) for s in ts.arrays["states"]]
        horizon = max(int(prov.get("horizon", T)), max(int(s["timestep"]) for s in states) + 1)
        env = OvercookedVecEnv(layout, num_envs=T, horizon=horizon, obs=None, auto_reset=False)
        env.set_state_dicts(states)
        enc = env.encode(bc.ENCODING)  # [T, 2, W, H, 26]
        seats = prov["seats"]
        humans = sorted(s["participant"] for s in seats if s["kind"] == "human")
        pair_id = "+".join(humans) if len(humans) == 2 else ""
        acts = np.asarray(ts.arrays["actions"], dtype=np.int64)
        for seat, s in enumerate(seats):
            if s["kind"] != "human":
                continue
            obs.append(enc[:, seat])
            actions.append(acts[:, seat])
            who += [s["participant"]] * T
            pair += [pair_id] * T
            game.append(np.full(T, g, dtype=np.int64))
            tstep.append(np.arange(T, dtype=np.int64))
    if not actions:
        raise ConcordError("the recorded games hold no step played by a person")
    return {"obs": np.concatenate(obs).astype(np.uint8, copy=False), "actions": np.concatenate(actions),
            "participant": np.array(who), "pair": np.array(pair), "game": np.concatenate(game),
            "timestep": np.concatenate(tstep)}


def build_play_proxies(sets: Sequence[TrajectorySet], layout: str, group: str = "participant",
                       budget: str = "quick", seed: int = 0,
                       progress: Callable[[str, int, float, float | None], Any] | None = None,
                       self_play_episodes: int = 16) -> list[PolicyRecord]:
    """BC proxies of the recorded people (see the module's docstring for the ids)."""
    if group not in GROUPS:
        raise ConcordError(f"--bc-group {group!r}: allowed values are {', '.join(GROUPS)}")
    budget_name, cfg = bc._budget(budget)
    from concordctl.teammates.play import Team, self_play
    from concordctl.teammates.store import check_id

    data = play_samples(sets, layout)
    chunks = data["game"] * (int(data["timestep"].max()) // cfg["chunk"] + 1) + data["timestep"] // cfg["chunk"]
    jobs: list[tuple[str, np.ndarray]] = []
    keys = data["participant"] if group == "participant" else data["pair"]
    for k in sorted(set(keys.tolist()) - {""}):
        jobs.append((f"bc-{k}", keys == k))
    if group == "pair" and not jobs:
        raise ConcordError("--bc-group pair: the recorded games hold no human + human game")
    jobs.append(("bc-play-pooled", np.ones(len(keys), dtype=bool)))
    records = []
    for name, mask in jobs:
        check_id(f"{layout}/{name}/final")
        cb = None if progress is None else (lambda e, tl, vl, _n=name: progress(_n, e, tl, vl))
        # validation holds out whole blocks of `chunk` steps; a person with one short game has one
        # block only, and then single samples are held out instead
        groups = chunks[mask] if np.unique(chunks[mask]).size >= 2 else None
        net, hist = bc.train_bc(data["obs"][mask], data["actions"][mask], epochs=cfg["epochs"], hidden=cfg["hidden"],
                                lr=cfg["lr"], batch_size=cfg["batch_size"], val_fraction=cfg["val_fraction"],
                                seed=seed, progress=cb, groups=groups, patience=cfg.get("patience"))
        net = bc.with_temperature(net, float(cfg.get("temperature", 1.0)))
        sp = self_play(layout, Team([net], [bc.ENCODING]), 0, episodes=self_play_episodes, seed=seed).stats()
        games = sorted({int(g) for g in np.unique(data["game"][mask])})
        base = bc.majority_baseline(data["actions"][mask], data["actions"][mask])
        provenance = {
            "kind": "bc", "layout": layout, "seed": int(seed), "checkpoint": "final",
            "training_steps": int(hist["steps"]), "budget": budget_name,
            "data": {"source": "concordctl play serve", "group": group, "sets": [sets[g].id for g in games],
                     "participants": sorted(set(data["participant"][mask].tolist())), "samples": int(mask.sum()),
                     "seats": "human"},
            "training": {"epochs_run": hist["epochs_run"], "best_epoch": hist["best_epoch"],
                         "steps_run": hist["steps_run"], "val_samples": hist["val_samples"],
                         "best_val_loss": hist["best_val_loss"], "hidden": list(cfg["hidden"]),
                         "lr": cfg["lr"], "batch_size": cfg["batch_size"],
                         "temperature": float(cfg.get("temperature", 1.0)),
                         "validation_split": "samples" if groups is None else f"blocks of {cfg['chunk']} steps"},
        }
        stats = {"validation": {"samples": hist["val_samples"], "cross_entropy": hist["best_val_loss"],
                                "majority_accuracy": base["accuracy"]}, **sp}
        rec = PolicyRecord(id=f"{layout}/{name}/final", architecture=net.architecture(), encoding=bc.ENCODING,
                           params=bc.to_arrays(net), provenance=provenance, stats=stats)
        rec.validate()
        records.append(rec)
    return records
