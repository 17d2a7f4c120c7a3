"""How often a Concord run's recogniser names the right teammate, checkpoint by checkpoint.

For checkpoint t of a run folder, every teammate met so far plays TRIALS recognition trials of R
episodes of uniformly random AI play (as the stream's `recognition_probe: random` tests); a trial
names the learned embedding nearest to the mean of its R last-step predictions. Printed: the share
of trials that name the right teammate, per teammate and on average, for the checkpoint's own
recogniser ("own") and for a recogniser trained afresh on the checkpoint's own buffer (the
episodes its training stored) with other recogniser settings, e.g.

    PYTHONPATH=. python docs/runs/2026-12-21-recogniser-epyc/recognition_accuracy.py RUN 4 \\
        own fresh fresh:recogniser_epochs=500:recogniser_patience=100

The recogniser does not feed back into training (it is trained after each teammate, and only read
at test), so a recogniser retrained on a checkpoint's buffer is the one a run with those settings
would have had, but for its random initialisation and draws. Needs the run's weights (checkpoints/).
"""

from __future__ import annotations

import copy
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

from concordctl.runs.run import build_learner, env_info, load_checkpoint, load_team, make_env, read_json
from concordctl.streams.spec import from_dict

TRIALS, R = 32, 2


def accuracy(learner, spec, team, t: int) -> torch.Tensor:
    """Share of right trials per teammate ``[t]`` for checkpoint ``t`` (1-based)."""
    members = np.repeat(np.arange(t), TRIALS * R)
    env = make_env(spec, team, len(members), 4242 + t)
    learner.gen.manual_seed(999 + t)
    params = {k: v.detach() for k, v in learner.actor_params(0).items()}  # ignored: eps 1 plays at random
    batch, _ = learner.rollout(env, members, eps=1.0, params=params)
    preds = learner.recognise(env, batch.records, batch.tm_actions)  # [E, emb]
    z_hat = preds.view(t, TRIALS, R, -1).mean(2).reshape(t * TRIALS, -1)
    known = learner.embeddings[:t].detach()
    named = torch.cdist(z_hat, known).argmin(-1).view(t, TRIALS)
    return (named == torch.arange(t)[:, None]).float().mean(1)


def main(run: Path, checkpoints: list[int], variants: list[str]) -> None:
    torch.set_num_threads(1)
    config = read_json(run / "config.json")
    spec = from_dict(config["stream"])
    team = load_team(spec)
    info = env_info(make_env(spec, team, 1, 0))
    for t in checkpoints:
        learner = build_learner(config, info)
        load_checkpoint(run, t, learner)
        learner.task = t - 1
        for k, v in enumerate(variants):
            kind, *settings = v.split(":")
            m = learner
            if kind == "fresh":
                m = copy.deepcopy(learner)
                for a, b in (s.split("=") for s in settings):
                    m.cfg = dataclasses.replace(m.cfg, **{a: type(getattr(m.cfg, a))(float(b))})
                torch.manual_seed(7 + t + 100 * k)
                for mod in m.recogniser.modules():
                    if hasattr(mod, "reset_parameters"):
                        mod.reset_parameters()
                t0 = time.perf_counter()
                stats = m.train_recogniser(make_env(spec, team, 1, 0), t - 1)
                print(f"  {v}: {stats['recogniser_epochs']} epochs, validation loss "
                      f"{stats['recogniser_val_loss']:.3f}, {time.perf_counter() - t0:.0f} s", flush=True)
            elif kind != "own":
                raise SystemExit(f"variant {v!r}: allowed 'own' or 'fresh[:setting=value...]'")
            acc = accuracy(m, spec, team, t)
            print(f"checkpoint {t} {v}: mean {acc.mean():.3f}; per teammate "
                  f"{' '.join(f'{a:.2f}' for a in acc.tolist())}", flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), [int(x) for x in sys.argv[2].split(",")], sys.argv[3:])
