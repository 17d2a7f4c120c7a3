"""The quick start's plan: the whole pipeline on the built-in default, and what of it already exists.

``concordctl quickstart`` builds a zoo of scripted role teammates on cramped_room
(:data:`ZOO_REQUEST`), trains each learner and seed on the ``quickstart`` stream, evaluates the
runs and writes a report.  This module decides what each step has to do; the command runs the
steps (:func:`concordctl.zoo.build.build_zoo`, the learners' training, the evaluation matrix, the
report) and prints them.

* :func:`plan_runs`: for each learner and seed, whether its run folder is reused (finished with
  the spec's current settings), continued (interrupted), trained again (``force``, or made with
  other settings, which are named) or trained from the start;
* :func:`needs_evaluation`: whether a run's matrix has to be computed (it was trained now, or its
  matrix is missing, incomplete or older than its last checkpoint).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

QUICK_LAYOUT = "cramped_room"
QUICK_STREAM = "quickstart"
QUICK_THREADS = 1  # one torch thread a run, one by one or side by side: the numbers do not depend on the cores
ACTIONS = ("reuse", "resume", "force", "fresh")


def quick_zoo() -> Path:
    return Path("zoo") / f"{QUICK_LAYOUT}.h5"


def zoo_request():
    """What the quick start's zoo step builds: the scripted teammates of cramped_room."""
    from concordctl.zoo.build import BuildRequest

    return BuildRequest(layout=QUICK_LAYOUT, scripted=True)


@dataclass(frozen=True)
class RunPlan:
    """One learner and seed of the quick start: its run folder and what training does with it.

    ``action``: ``reuse`` (finished with the current settings), ``resume`` (interrupted: continue
    from its last finished teammate), ``force`` (trained again from the start: asked for, or the
    folder holds a run of other settings, then named in ``differs``) or ``fresh`` (no run yet)."""

    run: Path
    algo: str
    seed: int
    action: str
    differs: tuple[str, ...] = ()

    @property
    def trains(self) -> bool:
        return self.action != "reuse"


def plan_runs(spec, algos: list[str], seeds: int, force: bool, results: Path = Path("results")) -> list[RunPlan]:
    """What training does for every learner of ``algos`` and seed 0 .. ``seeds`` - 1 on ``spec``."""
    from concordctl.runs.run import config_differences, read_json, run_config, run_name

    plans = []
    for algo in algos:
        for seed in range(seeds):
            run = results / run_name(spec.name, algo, seed)
            if force:
                plans.append(RunPlan(run, algo, seed, "force"))
                continue
            if not (run / "config.json").exists():
                plans.append(RunPlan(run, algo, seed, "fresh"))
                continue
            # a run made with other settings (an older quickstart.yaml, say) is not reused
            diff = config_differences(read_json(run / "config.json"),
                                      run_config(spec, algo, seed, {"threads": QUICK_THREADS}))
            if diff:
                plans.append(RunPlan(run, algo, seed, "force", tuple(diff)))
            elif (run / "state.json").exists() and read_json(run / "state.json").get("complete"):
                plans.append(RunPlan(run, algo, seed, "reuse"))
            else:  # an interrupted run continues
                plans.append(RunPlan(run, algo, seed, "resume"))
    return plans


def needs_evaluation(run: Path, trained_now: bool) -> bool:
    """Whether ``run``'s matrix has to be computed: trained now, or no complete matrix at least as
    new as its state."""
    from concordctl.runs.run import read_json

    m = run / "eval" / "matrix.json"
    if trained_now or not m.exists() or m.stat().st_mtime < (run / "state.json").stat().st_mtime:
        return True
    return not read_json(m).get("complete")


def report_pattern(spec, results: Path = Path("results")) -> str:
    """The run folders the quick start's report reads: every run of its stream."""
    return f"{results.as_posix()}/{spec.name}__*"


def train_args(plan: RunPlan, stream: str = QUICK_STREAM, out: Optional[Path] = None) -> list[str]:
    """The ``concordctl train`` arguments of a run of the plan, for a run trained in a process of its own."""
    args = ["train", "--stream", stream, "--algo", plan.algo, "--seed", str(plan.seed), "--threads", str(QUICK_THREADS)]
    if out is not None:
        args += ["--out", str(out)]
    if plan.action == "force":
        args.append("--force")
    elif plan.action == "resume":
        args.append("--resume")
    return args
