"""The zoo build planner: what ``concordctl zoo build`` trains, in which stage, what it reuses, and
where the records go.

:func:`build_zoo` takes a :class:`BuildRequest` (the command's options as typed fields) and returns
a :class:`BuildResult` (the records it stored, or what was already built).  It prints nothing: what
happens along the way reaches its ``on_event`` callback as typed events (:class:`StageStarted`,
:class:`StageProgress`, :class:`StageEnded`, :class:`SnapshotFound`, :class:`StageTimed`,
:class:`CarrollProtocol`, :class:`OnRay`, :class:`Notice`), which the CLI shows as progress bars
and lines.

The stages run in a fixed order: scripted teammates, the MEP (or self-play) population, the HSP
biased policies, the BC proxies of the 2019 players, the BC proxies of recorded players.  Entries
already in the zoo with the same budget and seed are kept (``force`` rebuilds them), and each stage
lands in the zoo as soon as it is done, so an interrupted build keeps the stages it finished.  The
MEP and HSP stages keep a training snapshot next to the zoo (:func:`snapshot_path`) and continue
from it when rerun.

Where the population stages train (``backend``):

* ``local``: in this process, one after the other; with ``jobs`` 2 (the default on two cores or
  more) the HSP stage trains in a second process while the MEP stage trains here
  (:mod:`concordctl.zoo.jobs`);
* ``ray``: each stage is a Ray task asking for one CPU per torch thread, on the cluster at
  ``address`` (or a Ray instance started in this process), see :mod:`concordctl.zoo.ray_stages`.

Either way each trainer seeds itself, so a stage gives the same records wherever it trains, and
this process is the zoo's only writer.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Union

from concordctl.errors import ConcordError

ZOO_DIR = Path("zoo")
BACKENDS = ("local", "ray")
BC_GROUPINGS = ("participant", "pair")
# --bc-groups-by: zoo.bc.WORKER_GROUPINGS, here without importing torch (a test keeps them equal)
BC_GROUPS_BY = ("stay_share", "rotation")
CHECKPOINT_TAGS = ("init", "mid", "final")


def default_zoo(layout: str) -> Path:
    """Where a layout's zoo lives unless told otherwise: ``zoo/<layout>.h5``."""
    return ZOO_DIR / f"{layout}.h5"


def snapshot_path(zoo: Path, stage: str) -> Path:
    """Where a population stage keeps its training snapshot until the stage is stored: a hidden
    file next to the zoo (``zoo/.cramped_room.h5.mep8.resume.npz``)."""
    zoo = Path(zoo)
    return zoo.with_name(f".{zoo.name}.{stage}.resume.npz")


@dataclass(frozen=True)
class BuildRequest:
    """What to build; the fields are ``zoo build``'s options (see its help)."""

    layout: str
    mep: int = 0
    alpha: float = 0.01
    hsp: int = 0
    hsp_candidates: Optional[int] = None
    bc_human: bool = False
    bc_rules: bool = True
    bc_pair_episodes: int = 100
    bc_groups: int = 0
    bc_groups_by: str = "stay_share"
    bc_from: tuple[Path, ...] = ()
    bc_group: str = "participant"
    scripted: bool = False
    budget: str = "quick"
    seed: int = 0
    force: bool = False
    threads: int = 1
    jobs: int = 0
    backend: str = "local"
    address: Optional[str] = None
    out: Optional[Path] = None


@dataclass
class BuildResult:
    """What a build did: the zoo file, the records it stored (in stage order), and, when it stored
    none, a phrase per thing asked that was found already built."""

    path: Path
    records: list
    already_built: list[str]


# ------------------------------------------------------------------------------------------ events
@dataclass(frozen=True)
class StageStarted:
    stage: str  # scripted, mep, hsp, bc, bc-from
    description: str


@dataclass(frozen=True)
class StageProgress:
    stage: str
    done: Optional[int] = None
    total: Optional[int] = None
    description: Optional[str] = None


@dataclass(frozen=True)
class StageEnded:
    stage: str


@dataclass(frozen=True)
class SnapshotFound:
    """A population stage will continue from this snapshot if its settings match."""

    label: str
    path: Path


@dataclass(frozen=True)
class StageTimed:
    """A population stage's training: env steps and rate; for HSP, ``kept`` of ``candidates``."""

    label: str
    env_steps: int
    env_steps_per_s: float
    kept: Optional[int] = None
    candidates: Optional[int] = None


@dataclass(frozen=True)
class CarrollProtocol:
    """The BC proxies' measurement against Carroll et al. 2019 (the h-proxy's ``carroll_protocol``)."""

    layout: str
    protocol: dict


@dataclass(frozen=True)
class OnRay:
    """The population stages run as Ray tasks on this cluster (``description``: nodes and CPUs)."""

    description: str
    stages: tuple[str, ...]


@dataclass(frozen=True)
class Notice:
    """A line worth saying (e.g. why the stages train here after all)."""

    text: str


BuildEvent = Union[StageStarted, StageProgress, StageEnded, SnapshotFound, StageTimed, CarrollProtocol, OnRay,
                   Notice]


@dataclass(frozen=True)
class PopulationStage:
    """One population stage as a trainer call: ``target`` (``module:function``) with ``kwargs``;
    the trainer also takes ``progress`` and ``snapshot``, and returns ``(records, timing)``."""

    name: str  # mep / hsp: the events' stage
    label: str  # MEP, SP, HSP: the lines' label
    snapshot: Path  # snapshot_path(zoo, e.g. "mep8")
    target: str
    kwargs: dict


# ------------------------------------------------------------------------------------------- checks
def check_request(req: BuildRequest) -> None:
    """The request's own errors, before the zoo is read or any work is done."""
    if not (req.bc_human or req.bc_from or req.mep or req.hsp or req.scripted):
        raise ConcordError("nothing to build: choose --mep N (an MEP population), --hsp M (HSP biased policies), "
                           "--bc-human (behaviour-cloned proxies of the 2019 human players) and/or --scripted "
                           "(rule-based teammates with fixed roles) and/or --bc-from GAMES (proxies of recorded players)")
    if req.hsp_candidates is not None and req.hsp_candidates < req.hsp:
        raise ConcordError(f"--hsp-candidates {req.hsp_candidates} is fewer than --hsp {req.hsp}")
    if req.bc_groups_by not in BC_GROUPS_BY:
        raise ConcordError(f"--bc-groups-by {req.bc_groups_by!r}: allowed values are {', '.join(BC_GROUPS_BY)}")
    if req.bc_groups_by != "stay_share" and not (req.bc_human and req.bc_groups):
        raise ConcordError(f"--bc-groups-by {req.bc_groups_by}: only with --bc-human --bc-groups N (the groups it forms)")
    if req.backend not in BACKENDS:
        raise ConcordError(f"--backend {req.backend!r}: allowed values are {', '.join(BACKENDS)}")
    if req.backend != "ray" and req.address is not None:
        raise ConcordError(f"--address {req.address}: only with --backend ray (the cluster its stages run on)")
    if req.backend == "ray":
        if req.jobs:
            raise ConcordError(f"--jobs {req.jobs}: only with --backend local; with --backend ray each population "
                               "stage is a Ray task")
        if importlib.util.find_spec("ray") is None:
            raise ConcordError("--backend ray needs Ray: pip install 'concordctl[cluster]' (or pip install "
                               "'ray[default]')")


def _check_stage_settings(req: BuildRequest) -> None:
    if req.bc_human or req.bc_from:
        from concordctl.zoo import bc

        if req.budget not in bc.BUDGETS:
            raise ConcordError(f"--budget {req.budget!r} for --bc-human/--bc-from: allowed values are "
                               f"{', '.join(bc.BUDGETS)}")
        if req.bc_group not in BC_GROUPINGS:
            raise ConcordError(f"--bc-group {req.bc_group!r}: allowed values are {', '.join(BC_GROUPINGS)}")
    if req.mep or req.hsp:
        from concordctl.zoo import ppo

        ppo.budget_config(req.budget)  # a bad budget fails before any work


def resolve_layout(layout: str):
    """The layout by name, alias or file (a layout file's layout: its zoo entries name it by its name)."""
    from concordctl.envs.overcooked import get_layout
    from concordctl.envs.overcooked.layouts import by_name

    return by_name(get_layout(layout), layout)


# --------------------------------------------------------------------------------------------- plan
def missing(req: BuildRequest, have: dict, ids: list[str]) -> list[str]:
    """The ``ids`` to (re)build: all with ``force``, else those not in the zoo with this budget and seed
    (``have``: id -> provenance of the zoo's entries)."""
    return [i for i in ids if req.force or not (i in have and have[i].get("budget") == req.budget
                                                  and have[i].get("seed") == req.seed)]


def bc_proxies_to_build(req: BuildRequest, layout: str, have: dict) -> bool:
    """Whether ``--bc-human`` has to (re)build the layout's BC proxies: they are written together, so
    any one missing (with this budget and seed) rebuilds the set, and so do group proxies grouped
    another way than ``--bc-groups-by`` asks."""
    groups = [f"{layout}/bc-g{k}/final" for k in range(req.bc_groups)]
    groups += [f"{layout}/bc-gp{k}/final" for k in range(req.bc_groups)]
    regrouped = [i for i in groups if i in have
                 and (have[i].get("data") or {}).get("grouping", {}).get("by", "stay_share") != req.bc_groups_by]
    return bool(regrouped or missing(req, have, [f"{layout}/bc-pooled/final", f"{layout}/h-proxy/final"] + groups))


def plan_populations(req: BuildRequest, layout: str, path: Path,
                     have: dict) -> tuple[Optional[PopulationStage], Optional[PopulationStage]]:
    """The MEP (self-play for one member) and HSP stages still to train for ``req`` on ``layout`` into the
    zoo ``path`` holding ``have``; None where the stage is not asked for or all its entries are there."""
    kind = "mep" if req.mep > 1 else "sp"
    mep = hsp = None
    if req.mep and missing(req, have, [f"{layout}/{kind}-{m}/{t}" for m in range(req.mep) for t in CHECKPOINT_TAGS]):
        mep = PopulationStage("mep", kind.upper(), snapshot_path(path, f"{kind}{req.mep}"),
                              "concordctl.zoo.ppo:mep_records",
                              {"layout": layout, "members": req.mep, "budget": req.budget, "seed": req.seed,
                               "alpha": req.alpha})
    n_cand = req.hsp_candidates or 2 * req.hsp
    if req.hsp and missing(req, have, [f"{layout}/hsp-{k}/{t}" for k in range(req.hsp) for t in CHECKPOINT_TAGS]):
        hsp = PopulationStage("hsp", "HSP", snapshot_path(path, f"hsp{n_cand}"), "concordctl.zoo.ppo:hsp_records",
                              {"layout": layout, "keep": req.hsp, "candidates": n_cand, "budget": req.budget,
                               "seed": req.seed})
    return mep, hsp


# -------------------------------------------------------------------------------------------- build
def build_zoo(req: BuildRequest, on_event: Callable[[BuildEvent], None] = lambda e: None) -> BuildResult:
    """Build what ``req`` asks into its zoo file (see the module's doc); returns what was stored.

    Bad requests raise :class:`ConcordError` before any work; the zoo is locked for the whole build
    (a second build of the same file is refused at once)."""
    from concordctl.fileio import ensure_writable_file
    from concordctl.teammates.store import lock_zoo

    from concordctl.threads import torch_threads

    lay = resolve_layout(req.layout)  # an unknown layout first, as the command always said
    check_request(req)
    path = req.out or default_zoo(lay.name)
    ensure_writable_file(path, "--out")
    with torch_threads(req.threads):
        build_lock = lock_zoo(path)  # held from here to the end: a second build of this zoo is refused at once
        try:
            return _Build(req, lay, Path(path), build_lock, on_event).run()
        finally:
            build_lock.release()


class _Build:
    """One build's state: what the zoo holds already, and the records stored so far."""

    def __init__(self, req: BuildRequest, lay, path: Path, build_lock, on_event):
        self.req, self.lay, self.path, self.lock, self.emit = req, lay, path, build_lock, on_event
        self.records: list = []
        self.have: dict = {}

    def missing(self, ids) -> list[str]:
        return missing(self.req, self.have, ids)

    def save(self, recs) -> None:
        """Each stage lands in the zoo as soon as it is done (atomically), so an interrupted build keeps
        the stages it finished and a rerun trains only the rest."""
        from concordctl.teammates.store import ZooWriter

        with ZooWriter(self.path, held=self.lock) as w:
            for rec in recs:
                w.put(rec)
        self.records.extend(recs)

    def stage_snapshot(self, stage: PopulationStage) -> Path:
        """Where a population stage keeps its snapshot; says so if the stage will continue from one."""
        if stage.snapshot.exists():
            self.emit(SnapshotFound(stage.label, stage.snapshot))
        return stage.snapshot

    def store(self, snap: Path, trained: tuple[list, dict]) -> dict:
        """A finished population stage: its records stored, then its snapshot removed; returns its timing."""
        recs, timing = trained
        self.save(recs)
        snap.unlink(missing_ok=True)
        return timing

    def run(self) -> BuildResult:
        from concordctl.teammates.store import Zoo

        req = self.req
        if self.path.exists():
            with Zoo(self.path) as z:
                self.have = {i: z.summary(i)["provenance"] for i in z.ids()}
        _check_stage_settings(req)
        mep, hsp = plan_populations(req, self.lay.name, self.path, self.have)
        with contextlib.ExitStack() as ray_held:
            runner = None
            if (mep or hsp) and req.backend == "ray":
                from concordctl.envs.overcooked.layouts import layout_names

                if self.lay.name in layout_names():
                    from concordctl.zoo.ray_stages import RayStages

                    # connected before any work: an address that does not answer is one error at once
                    runner = ray_held.enter_context(RayStages(req.address, req.threads))
                else:
                    self.emit(Notice(f"--backend ray: {self.lay.name} is a layout file's layout, known by name in "
                                     "this process only; its MEP and HSP stages train here"))
            self.scripted_stage()
            self.population_stages(mep, hsp, runner)
        self.bc_stages()
        if self.records:
            return BuildResult(self.path, self.records, [])
        trained = ([f"{'MEP' if req.mep > 1 else 'self-play'} x{req.mep}"] if req.mep else []) + (
            [f"HSP x{req.hsp}"] if req.hsp else []) + (["BC proxies"] if req.bc_human else [])
        asked = (["the scripted teammates (no budget: rule-based)"] if req.scripted else []) + (
            [f"{', '.join(trained)} (budget {req.budget}, seed {req.seed})"] if trained else [])
        return BuildResult(self.path, [], asked)

    # the stages
    def scripted_stage(self) -> None:
        req, lay = self.req, self.lay
        if not req.scripted:
            return
        from concordctl.teammates import scripted as scripted_mod

        ids = [f"{lay.name}/script-{r}" for r in scripted_mod.ROLES]
        if any(i not in self.have or self.have[i].get("seed") != req.seed for i in ids) or req.force:
            self.emit(StageStarted("scripted", f"scripted teammates on {lay.name}: measuring"))
            self.save(scripted_mod.scripted_records(lay.name, seed=req.seed))
            self.emit(StageEnded("scripted"))

    def population_stages(self, mep: Optional[PopulationStage], hsp: Optional[PopulationStage], runner) -> None:
        """The MEP and HSP stages still to train: on Ray with ``runner`` (a connected
        :class:`~concordctl.zoo.ray_stages.RayStages`), else here (and in a second process)."""
        if mep is None and hsp is None:
            return
        if runner is not None:
            self.population_on_ray(mep, hsp, runner)
            return
        from concordctl.envs.overcooked.layouts import layout_names

        # a layout file's layout is known by name in this process only: its stages train here
        elsewhere_ok = self.lay.name in layout_names()
        n_jobs = self.req.jobs or min(2, os.cpu_count() or 1)
        self.population_local(mep, hsp, n_jobs if elsewhere_ok else 1)

    def _describe(self, stage: PopulationStage) -> str:
        req, lay = self.req, self.lay
        if stage.name == "mep":
            return f"{stage.label} population of {req.mep} on {lay.name} ({req.budget})"
        return f"HSP: {stage.kwargs['candidates']} pairs on {lay.name} ({req.budget})"

    def _mep_progress(self, stage: PopulationStage, done: int, total: int, info: Optional[dict]) -> None:
        import numpy as np

        rets = [r for r in (info or {}).get("train_return", []) if r is not None]
        self.emit(StageProgress("mep", done, total, f"{stage.label} x{self.req.mep} on {self.lay.name}: train "
                                                    f"return {np.mean(rets) if rets else float('nan'):.1f}"))

    def _timed(self, stage: PopulationStage, timing: dict) -> None:
        self.emit(StageEnded(stage.name))
        kept = (self.req.hsp, stage.kwargs["candidates"]) if stage.name == "hsp" else (None, None)
        self.emit(StageTimed(stage.label, timing["env_steps"], timing["env_steps_per_s"], *kept))

    def population_local(self, mep: Optional[PopulationStage], hsp: Optional[PopulationStage], n_jobs: int) -> None:
        """Today's ``--jobs`` behaviour: MEP here, HSP here after it or (two jobs) in a second process."""
        from concordctl.zoo import ppo

        hsp_worker = None
        if hsp is not None:
            self.emit(StageStarted("hsp", self._describe(hsp)))

            def hsp_step(done, total, info=None):
                self.emit(StageProgress("hsp", done, total))

            if mep is not None and n_jobs > 1:
                from concordctl.zoo.jobs import StageProcess

                self.stage_snapshot(hsp)
                hsp_worker = StageProcess("HSP", hsp.target, {**hsp.kwargs, "snapshot": str(hsp.snapshot)},
                                          self.req.threads, hsp_step)
        try:
            if mep is not None:
                self.emit(StageStarted("mep", self._describe(mep)))

                def step(done, total, info):
                    self._mep_progress(mep, done, total, info)
                    if hsp_worker is not None:
                        hsp_worker.poll()

                snap = self.stage_snapshot(mep)
                timing = self.store(snap, ppo.mep_records(**mep.kwargs, progress=step, snapshot=snap))
                self._timed(mep, timing)
            if hsp is not None:
                if hsp_worker is not None:
                    timing = self.store(hsp.snapshot, hsp_worker.result())
                else:
                    snap = self.stage_snapshot(hsp)
                    timing = self.store(snap, ppo.hsp_records(**hsp.kwargs, progress=hsp_step, snapshot=snap))
                self._timed(hsp, timing)
        finally:
            if hsp_worker is not None:
                hsp_worker.stop()

    def population_on_ray(self, mep: Optional[PopulationStage], hsp: Optional[PopulationStage], runner) -> None:
        """Each stage a Ray task (both at once where the cluster has the CPUs), each stored as soon as it is
        done; the result lists them in stage order."""
        stages = [s for s in (mep, hsp) if s is not None]

        def progress(stage: PopulationStage, done: int, total: int, info: Optional[dict]) -> None:
            if stage.name == "mep":
                self._mep_progress(stage, done, total, info)
            else:
                self.emit(StageProgress("hsp", done, total))

        first = len(self.records)
        self.emit(OnRay(runner.describe(), tuple(s.label for s in stages)))
        for s in sorted(stages, key=lambda s: s.name != "hsp"):  # the bars in a local build's order
            self.emit(StageStarted(s.name, self._describe(s)))
        for s in stages:
            self.stage_snapshot(s)
        stored = {}
        for stage, trained in runner.run(stages, progress):  # each stored as soon as it is done
            stored[stage.name] = trained[0]
            self._timed(stage, self.store(stage.snapshot, trained))
        # the result lists them in stage order (MEP, then HSP), as a local build does
        self.records[first:] = [r for s in stages for r in stored[s.name]]

    def bc_stages(self) -> None:
        req, lay = self.req, self.lay
        if req.bc_human:
            from concordctl.zoo import bc

            if bc_proxies_to_build(req, lay.name, self.have):
                self.emit(StageStarted("bc", f"BC proxies of {lay.name} ({req.budget}): reading the human data"))

                def bc_step(name, epoch, train_loss, val_loss):
                    self.emit(StageProgress("bc", description=f"BC proxies of {lay.name} ({req.budget}): {name}, "
                                                              f"epoch {epoch}, validation loss {val_loss:.3f}"))

                from concordctl.teammates.play import CARROLL_RULES

                self.save(bc.build_bc_proxies(lay.name, budget=req.budget, seed=req.seed, progress=bc_step,
                                              rules=CARROLL_RULES if req.bc_rules else None,
                                              pair_episodes=req.bc_pair_episodes, groups=req.bc_groups,
                                              group_by=req.bc_groups_by))
                proto = self.records[-1].stats.get("carroll_protocol")
                if proto:
                    self.emit(CarrollProtocol(lay.name, proto))
                self.emit(StageEnded("bc"))
        if req.bc_from:  # recordings grow, so these proxies are rebuilt every time
            from concordctl.zoo.game_proxies import build_play_proxies
            from concordctl.zoo.game_records import read_sets

            self.emit(StageStarted("bc-from", f"BC proxies of the recorded players on {lay.name} ({req.budget})"))
            self.save(build_play_proxies(read_sets(list(req.bc_from)), lay.name, group=req.bc_group,
                                         budget=req.budget, seed=req.seed))
            self.emit(StageEnded("bc-from"))
