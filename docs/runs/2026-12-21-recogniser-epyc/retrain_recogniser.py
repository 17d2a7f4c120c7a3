"""A copy of a Concord run whose recogniser is retrained with other settings, checkpoint by checkpoint.

    PYTHONPATH=. python docs/runs/2026-12-21-recogniser-epyc/retrain_recogniser.py RUN OUT \\
        recogniser_epochs=500 recogniser_patience=100
    concordctl eval matrix --run OUT

The recogniser is trained after each teammate and only read at test: nothing of the actor's or
the critic's training depends on it. So a run that differs only in the recogniser's settings is
this copy: every checkpoint's weights as the run left them, but for the recogniser, which is
trained as the run would train it, from the previous checkpoint's retrained recogniser on the
checkpoint's own buffer (the episodes the run stored), with torch seeded by (seed, teammate).
The copy's config.json carries the new settings (RETRAINED.md says so); its state.json and curves are the run's.
Needs the run's weights (checkpoints/).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch

from concordctl.runs.run import (build_learner, checkpoint_dir, env_info, finished_tasks, load_checkpoint, load_team,
                                 make_env, read_json, save_checkpoint)
from concordctl.streams.spec import from_dict


def main(run: Path, out: Path, settings: list[str]) -> None:
    torch.set_num_threads(1)
    if out.exists():
        raise SystemExit(f"{out}: exists")
    config = read_json(run / "config.json")
    new = {}
    for s in settings:
        key, value = s.split("=")
        current = config["learner"].get(key)
        if value in ("true", "false"):
            new[key] = value == "true"
        else:
            new[key] = type(current)(float(value)) if isinstance(current, (int, float)) else value
    spec = from_dict(config["stream"])
    team = load_team(spec)
    info = env_info(make_env(spec, team, 1, 0))
    n = finished_tasks(run, len(spec.tasks))
    shutil.copytree(run, out, ignore=shutil.ignore_patterns("checkpoints", "eval"))
    config["learner"].update(new)
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    (out / "RETRAINED.md").write_text(f"A copy of {run} with the recogniser retrained at {new} by "
                                      "docs/runs/2026-12-21-recogniser-epyc/retrain_recogniser.py.\n")
    previous = None
    for t in range(1, n + 1):
        learner = build_learner(config, info)
        meta = load_checkpoint(run, t, learner)
        learner.task = t - 1
        if previous is not None:
            learner.recogniser.load_state_dict(previous)
        torch.manual_seed(int(config["seed"]) * 1000 + t + 555)
        t0 = time.perf_counter()
        stats = learner.train_recogniser(make_env(spec, team, 1, 0), t - 1)
        print(f"teammate {t}: {stats['recogniser_epochs']} epochs, validation loss "
              f"{stats['recogniser_val_loss']:.3f}, {time.perf_counter() - t0:.0f} s", flush=True)
        previous = {k: v.clone() for k, v in learner.recogniser.state_dict().items()}
        save_checkpoint(out, learner, t, {**meta, "recogniser_retrained": stats})
        for name in learner.state_files:  # the rest of the checkpoint is the run's own
            old = np.load(checkpoint_dir(run, t) / f"{name}.npz")
            mine = np.load(checkpoint_dir(out, t) / f"{name}.npz")
            for k in old.files:
                if not k.startswith("recogniser.") and not np.array_equal(old[k], mine[k]):
                    raise SystemExit(f"checkpoint {t}: {name}.npz {k} differs from the run's")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:])
