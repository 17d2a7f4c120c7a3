"""``concordctl zoo``: build, import, list, show, remove, cross-play and compare teammates in an HDF5 zoo."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from concordctl.cli import limits
from concordctl.zoo import budget_costs
from concordctl.zoo.build import ZOO_DIR, default_zoo
from concordctl.errors import ConcordError

app = typer.Typer(help="Teammate zoo: build, import, list, show, remove, cross-play.\n\nBuild self-play / MEP / HSP "
                       "populations, scripted teammates and BC proxies of the 2019 players, import checkpoints and "
                       "the human trials, list, show, remove, cross-play and diversity.", no_args_is_help=True)
console = Console()




def resolve_zoo(zoo: Optional[Path], ids: Optional[str] = None) -> Path:
    """The zoo file a command uses: ``--zoo``, or the only ``zoo/*.h5`` there is; where there are
    several, the one of the layout that ``ids`` (an id, or comma-separated ids or patterns) all
    start with, ``zoo/<layout>.h5`` as ``zoo build`` names it (the repository keeps
    ``zoo/coordination_ring.h5``, so a quick start's ``zoo/cramped_room.h5`` makes two)."""
    if zoo is not None:
        return zoo
    found = sorted(ZOO_DIR.glob("*.h5"))
    if len(found) == 1:
        return found[0]
    if not found:
        raise ConcordError(f"no zoo file in {ZOO_DIR}/; build one with `concordctl zoo build` or name one with --zoo")
    layouts = {x.strip().split("/")[0] for x in (ids or "").split(",") if x.strip()}
    own = ZOO_DIR / f"{layouts.pop()}.h5" if len(layouts) == 1 else None
    if own in found:
        return own
    raise ConcordError(f"several zoo files in {ZOO_DIR}/ ({', '.join(str(f) for f in found)}); name one with --zoo")


def _progress():
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=Console(stderr=True), transient=True)


@app.command("build")
def build(layout: str = typer.Option(..., help="Layout to build teammates for (name, alias or file)."),
          mep: int = typer.Option(0, "--mep", **limits.POPULATION, help="Size of an MEP population to train (init / mid / final of each)."),
          alpha: float = typer.Option(0.01, min=0.0, max=10.0, callback=limits.finite, help="MEP population-entropy bonus weight."),
          hsp: int = typer.Option(0, "--hsp", **limits.POPULATION, help="HSP biased policies to keep (the most diverse of the candidates)."),
          hsp_candidates: Optional[int] = typer.Option(None, "--hsp-candidates", **limits.HSP_CANDIDATES,
                                                       help="HSP pairs to train (default 2 x --hsp)."),
          bc_human: bool = typer.Option(False, "--bc-human",
                                        help="Behaviour-cloned proxies of the 2019 human players (one per worker, one "
                                             "pooled = the train-split BC, and the held-out-split h-proxy), with "
                                             "Carroll et al.'s protocol measured (see `zoo show <layout>/h-proxy/final`)."),
          bc_rules: bool = typer.Option(True, "--bc-rules/--no-bc-rules",
                                        help="Play the BC proxies with Carroll et al.'s play-time rules (no waits, "
                                             "unblock after 3 steps stuck), recorded in each policy."),
          bc_pair_episodes: int = typer.Option(100, "--bc-pair-episodes", min=1,
                                               help="Games per seat order of the train-split BC with the h-proxy."),
          bc_groups: int = typer.Option(0, "--bc-groups", min=0, max=8,
                                        help="Also BC proxies of N groups of alike train workers, the teammates of "
                                             "stream_specs/humans_*.yaml: <layout>/bc-g<k>/final trained on the group's "
                                             "games alone, <layout>/bc-gp<k>/final the pooled proxy fine-tuned on them."),
          bc_groups_by: str = typer.Option("stay_share", "--bc-groups-by", help="--bc-groups: what makes train "
                                           "workers alike: stay_share (how often they paused) or rotation (how much "
                                           "they kept to one way round the layout; for coordination_ring)."),
          bc_from: list[Path] = typer.Option([], "--bc-from", help="Recorded browser games (`play serve`: files or "
                                             "folders, repeatable) to clone BC proxies of the people from."),
          bc_group: str = typer.Option("participant", "--bc-group", help="--bc-from: a proxy per participant or per "
                                       "pair (of people who played together), and a pooled one."),
          scripted: bool = typer.Option(False, "--scripted",
                                        help="Rule-based teammates with fixed roles: script-onion (only fetches onions), "
                                             "script-dish (only serves) and script-all (both)."),
          budget: str = typer.Option("quick", help="Env steps a member for --mep / --hsp: "
                                                   + budget_costs.budget_help()),
          seed: int = typer.Option(0, **limits.SEED),
          force: bool = typer.Option(False, "--force", help="Rebuild entries that already exist with the same budget and seed."),
          threads: int = typer.Option(1, **limits.THREADS, help="Torch threads (the small policies gain little from more)."),
          jobs: int = typer.Option(0, min=0, max=2, help="--backend local: processes for the MEP and HSP stages: 2 "
                                   "trains both at once, 1 one after the other; 0 (default): 2 where the machine has "
                                   "2 cores or more."),
          backend: str = typer.Option("local", "--backend", help="Where the MEP and HSP stages train: local (this "
                                      "process, and a second one with --jobs 2) or ray (each stage a Ray task asking "
                                      "for --threads CPUs, both at once; needs the 'cluster' extra)."),
          address: Optional[str] = typer.Option(None, "--address", help="--backend ray: the Ray cluster, auto (the one "
                                                "`ray start` made on this machine) or HOST:PORT (default: a Ray "
                                                "instance started in this process)."),
          out: Optional[Path] = typer.Option(None, help="Zoo file (default zoo/<layout>.h5)."),
          all_rows: bool = typer.Option(False, "--all", help="List every entry built (init and mid checkpoints "
                                                             "too), not only the finals, grouped by kind.")):
    """Train teammates and add them to the zoo.  Entries already built with the same budget and
    seed are kept, so rerunning an interrupted build only trains what is missing.  Each stage
    (scripted, MEP, HSP, BC) is written as soon as it is done; the file is replaced atomically every
    time, so a killed build leaves the zoo as it was after its last finished stage.  The MEP and HSP
    stages also keep a snapshot of their training next to the zoo (after every checkpoint
    evaluation): rerun, a cut-off stage continues from it to the numbers of an uninterrupted build.
    With both --mep and --hsp and two jobs, the HSP stage trains in a second process while the MEP
    stage trains in this one (the same records as one after the other; this process writes both).
    With --backend ray each of the two stages is a Ray task instead, on the cluster at --address
    (the same records again; this process still writes the zoo)."""
    from concordctl.zoo.build import BuildRequest, build_zoo

    req = BuildRequest(layout=layout, mep=mep, alpha=alpha, hsp=hsp, hsp_candidates=hsp_candidates, bc_human=bc_human,
                       bc_rules=bc_rules, bc_pair_episodes=bc_pair_episodes, bc_groups=bc_groups,
                       bc_groups_by=bc_groups_by,
                       bc_from=tuple(bc_from), bc_group=bc_group, scripted=scripted, budget=budget, seed=seed,
                       force=force, threads=threads, jobs=jobs, backend=backend, address=address, out=out)
    display = BuildDisplay()
    try:
        result = build_zoo(req, display)
    finally:
        display.close()
    print_build_result(result, all_rows)


class BuildDisplay:
    """``zoo build``'s events (:mod:`concordctl.zoo.build`) as progress bars on stderr and lines: the
    snapshot notes and the Carroll table on stdout, the stages' timings through the bars' console."""

    def __init__(self):
        self.progress = None
        self.tasks: dict[str, int] = {}

    def _bars(self):
        if self.progress is None:
            self.progress = _progress()
            self.progress.start()
        return self.progress

    def __call__(self, event) -> None:
        from concordctl.zoo import build as b

        if isinstance(event, b.StageStarted):
            self.tasks[event.stage] = self._bars().add_task(event.description, total=None)
        elif isinstance(event, b.StageProgress):
            fields = {"completed": event.done, "total": event.total, "description": event.description}
            self._bars().update(self.tasks[event.stage], **{k: v for k, v in fields.items() if v is not None})
        elif isinstance(event, b.StageEnded):
            self._bars().remove_task(self.tasks.pop(event.stage))
        elif isinstance(event, b.SnapshotFound):
            console.print(f"{event.label}: continuing from the snapshot {event.path} if its settings match")
        elif isinstance(event, b.StageTimed):
            line = f"{event.label}: {event.env_steps:,} env steps, {event.env_steps_per_s:,.0f} env steps/s learning included"
            if event.kept is not None:
                line += f"; kept {event.kept} of {event.candidates} by event-profile diversity"
            self._bars().console.print(line)
        elif isinstance(event, b.CarrollProtocol):
            console.print(carroll_table(event.layout, event.protocol))
        elif isinstance(event, b.OnRay):
            console.print(f"{' and '.join(event.stages)} as Ray tasks on {event.description}")
        elif isinstance(event, b.Notice):
            console.print(event.text, soft_wrap=True)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


def print_build_result(result, all_rows: bool = False) -> None:
    """What ``zoo build`` ends with: the table of the entries built, or what was already there."""
    if not result.records:
        console.print(f"{result.path}: already built: {'; '.join(result.already_built)}; --force rebuilds",
                      soft_wrap=True)
        return
    console.print(build_table(result.path, result.records, all_rows))


def build_table(path: Path, records: list, all_rows: bool = False) -> Table:
    """The table ``zoo build`` ends with: one section per kind; the final checkpoints only unless
    ``all_rows`` (init and mid too); the held-out column only where BC proxies were built; scripted
    teammates with their partners' returns (alone, each plays one role and scores 0 by design)."""
    shown = [r for r in records if all_rows or r.provenance.get("checkpoint") in (None, "final")]
    bc = any(r.stats.get("heldout") for r in shown)
    scripted = any(r.provenance.get("kind") == "scripted" for r in shown)
    hidden = len(records) - len(shown)
    table = Table(title=f"{path}: {len(records)} entries built" + (f", {len(shown)} shown" if hidden else ""),
                  caption=(f"{hidden} init / mid checkpoints not shown (--all lists them)" if hidden else None))
    cols = ["id", "budget", "self-play return"] + (["with the other roles"] if scripted else []) + (
        ["held-out accuracy (majority)"] if bc else [])
    for col in cols:
        table.add_column(col, justify="left" if col in ("id", "budget", "with the other roles") else "right",
                         no_wrap=col == "id")
    kind = None
    for rec in shown:
        k = rec.provenance.get("kind")
        if kind is not None and k != kind:
            table.add_section()
        kind = k
        sp = rec.stats["sparse_return"]
        ret = f"{sp['mean']:.1f} ± {sp['std']:.1f}"
        row = [escape(rec.id), escape(str(rec.provenance.get("budget", "-"))), ret]
        if scripted:
            partners = rec.stats.get("partner_sparse_return") or {}
            row.append(", ".join(f"{escape(n)} {v['mean']:.1f}" for n, v in partners.items()))
            if k == "scripted" and rec.provenance.get("role") != "all":
                row[2] += " *"
        if bc:
            h = rec.stats.get("heldout")
            row.append(f"{h['accuracy']:.3f} ({h['majority_accuracy']:.3f})" if h else "")
        table.add_row(*row)
    if scripted:
        note = ("* plays one role only (fetching onions or serving), so two copies of it score 0 by "
                "design; its returns with the other roles are beside it")
        table.caption = f"{table.caption}; {note}" if table.caption else note
    return table


def carroll_table(layout: str, proto: dict) -> Table:
    """Our train-split BC and h-proxy beside Carroll et al. 2019's numbers (an h-proxy's ``carroll_protocol``)."""
    h, pairs, ref, ok = proto["bc_train_heldout"], proto["pairs"], proto["carroll"], proto["targets"]
    hh = proto["human_human"]
    table = Table(title=f"Carroll et al. 2019's protocol on {layout} (sparse return per {pairs['horizon']}-step game)")
    for col in ("", "ours", "Carroll et al.", "target"):
        table.add_column(col, justify="left" if not col else "right")

    def mark(key):
        return "[green]met[/]" if ok.get(key) else "[red]not met[/]"

    def ret(r):
        return f"{r['mean']:.1f} ± {r['stderr']:.1f} ({r['episodes']})"

    table.add_row("held-out accuracy, STAY included", f"{h['accuracy']:.3f}", f"{ref['accuracy']:.3f}", mark("accuracy"))
    table.add_row("held-out cross-entropy, STAY included", f"{h['cross_entropy']:.3f}", f"{ref['cross_entropy']:.3f}",
                  mark("cross_entropy"))
    table.add_row("majority baseline: accuracy / cross-entropy",
                  f"{h['majority_accuracy']:.3f} / {h['majority_cross_entropy']:.3f}", "", "")
    if "accuracy_no_stay" in h:
        table.add_row("among moves: accuracy / cross-entropy",
                      f"{h['accuracy_no_stay']:.3f} / {h['cross_entropy_no_stay']:.3f}", "", "")
        table.add_row("among moves, majority: accuracy / cross-entropy",
                      f"{h['majority_accuracy_no_stay']:.3f} / {h['majority_cross_entropy_no_stay']:.3f}", "", "")
    table.add_row("BC_train + H_proxy (BC_train in seat 1)", ret(pairs["bc_train_first"]),
                  f"{ref['bc_train_h_proxy'][0]:.1f}", "")
    table.add_row("H_proxy + BC_train (H_proxy in seat 1)", ret(pairs["h_proxy_first"]),
                  f"{ref['bc_train_h_proxy'][1]:.1f}", "")
    table.add_row("mean of the two seat orders", f"{pairs['mean_of_orders']:.1f}",
                  f"{sum(ref['bc_train_h_proxy']) / 2:.1f}", mark("pair_return"))
    table.add_row("H_proxy with itself", ret(pairs["h_proxy_self_play"]), f"{ref['h_proxy_self_play']:.1f}", "")
    table.add_row("human-human in the data (test / train)",
                  f"{hh['test']['per_horizon']:.1f} / {hh['train']['per_horizon']:.1f}", f"{ref['human_human']:.1f}", "")
    return table


@app.command("bench")
def bench(layout: str = typer.Option("coordination_ring", help="Layout name, alias or file."),
          members: int = typer.Option(1, min=1, max=limits.POPULATION["max"], help="Population size (1: plain self-play; more: MEP with its bonus)."),
          updates: int = typer.Option(10, **limits.PPO_UPDATES, help="PPO updates per run (64 envs x 100 steps per member each)."),
          repeats: int = typer.Option(3, **limits.REPEATS, help="Runs of each, interleaved; the best of each counts."),
          seed: int = typer.Option(0, **limits.SEED),
          json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")):
    """Time self-play PPO as `zoo build` trains it.

    Times it (rollout and learning, one torch thread, the
    default budget's settings) against the same trainer with the full first-layer product
    (`compact_inputs: false`), in the same run, and prints both rates and their ratio."""
    from concordctl.envs.overcooked.layouts import get_layout
    from concordctl.zoo.ppo import bench as run_bench

    name = get_layout(layout).name  # an unknown layout: one clear error
    with Console(stderr=True).status(f"PPO on {name}: {repeats} x {updates} updates of each trainer"):
        result = run_bench(layout, members, updates, repeats, seed)
    result["layout"] = name
    if json_out:
        print(json.dumps(result))
        return
    table = Table(title=f"Self-play PPO on {name}, {members} member(s) (best of {repeats} runs of {updates} updates)",
                  caption="env steps per second, rollout and learning (evaluations not counted)")
    table.add_column("")
    table.add_column("env steps/s", justify="right")
    table.add_row("zoo build's trainer (compact first layer)", f"{result['env_steps_per_s']:,.0f}")
    table.add_row("reference: the full first-layer product", f"{result['reference_env_steps_per_s']:,.0f}")
    table.add_row("[bold]ratio[/]", f"[bold]{result['ratio']:,.2f}x[/]")
    console.print(table)


@app.command("build-combat")
def build_combat(map_name: str = typer.Option(..., "--map", help="Combat map: 3m, 4m, 2s1z or 2z1s."),
                 steps: str = typer.Option("default", help="Env steps of the DOP team (e.g. 2M; default: 2M)."),
                 seed: int = typer.Option(0, **limits.SEED),
                 eval_every: str = typer.Option("50k", "--eval-every", help="Env steps between evaluated snapshots."),
                 eval_episodes: int = typer.Option(64, "--eval-episodes", min=8, max=limits.EPISODES["max"],
                                                   help="Battles per snapshot evaluation."),
                 final_episodes: int = typer.Option(256, "--final-episodes", min=8, max=limits.EPISODES["max"],
                                                    help="Battles measuring each kept teammate's win rate."),
                 force: bool = typer.Option(False, "--force", help="Retrain a team already in the zoo with the same steps and seed."),
                 threads: int = typer.Option(1, **limits.THREADS, help="Torch threads."),
                 out: Optional[Path] = typer.Option(None, help="Zoo file (default zoo/combat.h5).")):
    """Train a DOP team on a combat map: poor, medium and expert teammates.

    Trains the team and keeps three of its snapshots as poor / medium / expert
    teammates (ids <map>/dop-<seed>/poor|medium|expert) with their measured win rates."""
    from concordctl.envs.combat.maps import get_map
    from concordctl.learners.budget import steps_option
    from concordctl.fileio import ensure_writable_file
    from concordctl.zoo import combat_teams
    from concordctl.teammates.store import lock_zoo

    m = get_map(map_name)
    n_steps = combat_teams.DEFAULT_STEPS[m.name] if steps == "default" else steps_option(steps, "--steps")
    every = steps_option(eval_every, "--eval-every")
    if n_steps < 3 * every:
        raise ConcordError(f"--steps {n_steps:,} leaves fewer than three trained snapshots at --eval-every {every:,}; "
                           "lower --eval-every or raise --steps")
    path = out or ZOO_DIR / "combat.h5"
    ensure_writable_file(path, "--out")
    with lock_zoo(path) as build_lock:  # held from the start: a second build of this zoo is refused at once
        _build_combat_team(path, m, n_steps, seed, every, eval_episodes, final_episodes, force, threads, build_lock)


def _build_combat_team(path, m, n_steps, seed, every, eval_episodes, final_episodes, force, threads,
                       build_lock) -> None:
    from concordctl.zoo import combat_teams
    from concordctl.teammates.store import Zoo, ZooWriter

    ids = [f"{m.name}/dop-{seed}/{lvl}" for lvl in combat_teams.LEVELS]
    if path.exists() and not force:
        with Zoo(path) as z:
            prov = [z.summary(i)["provenance"] if i in z else None for i in ids]
        if all(p is not None and p.get("budget") == str(n_steps) for p in prov):
            console.print(f"{path}: {m.name} team {seed} is already built with {n_steps:,} steps; --force retrains it")
            return
    with _progress() as progress:
        task = progress.add_task(f"DOP team on {m.name}", total=n_steps)

        def step(done, total, info):
            progress.update(task, completed=done, description=(
                f"DOP team on {m.name}: train win {info['train_win_rate']:.2f}, last eval {info['eval_win_rate']:.2f}"))

        records, summary = combat_teams.team_records(m.name, n_steps, seed, every, eval_episodes, final_episodes,
                                                     {"threads": threads}, progress=step)
    with ZooWriter(path, held=build_lock) as w:
        for rec in records:
            w.put(rec)
    console.print(f"DOP team on {m.name}: {summary['env_steps']:,} env steps in {summary['seconds']:.0f} s "
                  f"({summary['env_steps_per_s']:,.0f} env steps/s learning included); best evaluated win rate "
                  f"{max(h['win_rate'] for h in summary['history']):.2f}")
    table = Table(title=f"{path}: {len(records)} teammates")
    for col in ("id", "trained steps", "win rate", "return"):
        table.add_column(col, justify="left" if col == "id" else "right", no_wrap=col == "id")
    for rec in records:
        table.add_row(escape(rec.id), f"{rec.provenance['training_steps']:,}",
                      f"{rec.stats['win_rate']:.3f} ({rec.stats['episodes']} battles)",
                      f"{rec.stats['sparse_return']['mean']:.2f}")
    console.print(table)


@app.command("import")
def import_policies(files: list[Path] = typer.Argument(..., metavar="FILE...", help="Actor checkpoints (state dicts)."),
                    fmt: str = typer.Option(..., "--format", help="Checkpoint format: hsp-ractor (HSP's CNN R_Actor)."),
                    layout: str = typer.Option(..., help="Layout the policies were trained on (name, alias or file)."),
                    name: Optional[str] = typer.Option(None, "--name", help="Ids <layout>/NAME-<n>/final in the "
                                                       "order given (default <layout>/<file stem>/final)."),
                    encoding: Optional[str] = typer.Option(None, help="lossless or lossless20 (default: lossless20 "
                                                           "for onion-only layouts, else lossless)."),
                    episodes: int = typer.Option(32, **limits.EPISODES, help="Self-play episodes (400 steps, sampled actions) "
                                                 "measured in our engine for the stats: mean and standard error."),
                    seed: int = typer.Option(0, **limits.SEED),
                    force: bool = typer.Option(False, "--force", help="Replace entries of these ids that hold other weights."),
                    threads: int = typer.Option(1, **limits.THREADS, help="Torch threads for the self-play games."),
                    zoo: Optional[Path] = typer.Option(None, "--zoo", help="Zoo file (default zoo/<layout>.h5).")):
    """Import actor checkpoints trained elsewhere.

    They become zoo policies (kind ``imported``, the file's
    name and sha256 in the provenance), with their self-play stats measured in our engine.
    Checkpoints are read with ``torch.load(weights_only=True)``: plain state dicts only."""
    from concordctl.envs.overcooked import get_layout
    from concordctl.zoo.hsp_import import check_format, entry_ids, import_records, sha256_file
    from concordctl.teammates.store import Zoo, ZooWriter

    import torch

    torch.set_num_threads(threads)
    check_format(fmt)
    lay = get_layout(layout)
    path = zoo or default_zoo(lay.name)
    _writable_zoo(path)
    for f in files:
        if not f.is_file():
            raise ConcordError(f"{f}: checkpoint file not found")
    ids = entry_ids(lay.name, files, name)
    todo = list(range(len(files)))
    if path.exists():
        with Zoo(path) as z:
            have = {i: z.summary(i)["provenance"] for i in ids if i in z}
        for k, (f, i) in enumerate(zip(files, ids)):
            if i in have and not force:
                if have[i].get("source_sha256") != sha256_file(f):
                    raise ConcordError(f"{path}: {i} already holds other weights "
                                       f"({have[i].get('source_file', 'not imported')}); --force replaces it, "
                                       "--name PREFIX imports under other ids")
                todo.remove(k)
                console.print(f"{path}: {escape(i)} already holds {f.name}; kept")
    if not todo:
        return
    with _progress() as progress:
        task = progress.add_task(f"importing {len(todo)} checkpoints, {episodes} self-play episodes each", total=None)
        records = import_records(lay.name, [files[k] for k in todo], fmt=fmt, encoding=encoding,
                                 episodes=episodes, seed=seed, ids=[ids[k] for k in todo])
        progress.remove_task(task)
    with ZooWriter(path) as w:
        for rec in records:
            w.put(rec)
    table = Table(title=f"{path}: {len(records)} policies imported ({fmt}, encoding {records[0].encoding})")
    for col in ("id", "source", "self-play return (mean ± s.e.)", "std"):
        table.add_column(col, justify="left" if col in ("id", "source") else "right", no_wrap=col != "source")
    for rec in records:
        sp = rec.stats["sparse_return"]
        se = "(1 episode: no s.e.)" if sp["stderr"] is None else f"± {sp['stderr']:.1f}"
        table.add_row(escape(rec.id), escape(rec.provenance["source_file"]), f"{sp['mean']:.1f} {se}",
                      f"{sp['std']:.1f}")
    console.print(table)
    console.print(f"self-play in our engine: {episodes} episodes of 400 steps per policy, sampled actions; "
                  f"s.e. = sample standard deviation / sqrt({episodes})")


@app.command("import-human")
def import_human(layout: str = typer.Option(..., help="One of the five layouts of the 2019 data."),
                 split: str = typer.Option("both", help="train, test or both."),
                 cook_time_cap: int = typer.Option(20, **limits.COOK_TIME_CAP, help="Cap of the JavaScript game's cook counter."),
                 zoo: Optional[Path] = typer.Option(None, "--zoo", help="Zoo file (default zoo/<layout>.h5).")):
    """Store the 2019 human trials of a layout in the zoo.

    As trajectory sets
    (``human/<layout>/<split>``: the recorded states as JSON, joint actions, rewards, workers, games)."""
    from concordctl.envs.overcooked import get_layout
    from concordctl.envs.overcooked import human_data as hd
    from concordctl.teammates.store import TrajectorySet, ZooWriter

    lay = get_layout(layout)
    if split not in ("train", "test", "both"):
        raise ConcordError(f"--split {split!r}: allowed values are train, test, both")
    path = zoo or default_zoo(lay.name)
    _writable_zoo(path)
    sets = []
    for sp in (["train", "test"] if split == "both" else [split]):
        games = hd.load_games(sp, layouts=[lay.name], cook_time_cap=cook_time_cap)
        states = [json.dumps(s) for g in games for s in g.states]
        arrays = {
            "states": np.array(states, dtype=object),
            "actions": np.concatenate([g.actions for g in games]).astype(np.int8),
            "rewards": np.concatenate([np.asarray(g.rewards, dtype=np.float32) * hd.REWARD_FACTOR for g in games]),
            "worker": np.concatenate([np.full(len(g), g.worker, dtype=np.int32) for g in games]),
            "game": np.concatenate([np.full(len(g), i, dtype=np.int32) for i, g in enumerate(games)]),
            "timestep": np.concatenate([np.arange(len(g), dtype=np.int32) for g in games]),
        }
        prov = {"kind": "human", "source": "overcooked-ai 1.1.0 clean_%s_trials" % sp, "split": sp,
                "layout": lay.name, "data_layout_name": hd.HUMAN_LAYOUTS[lay.name], "cook_time_cap": cook_time_cap,
                "games": len(games), "workers": sorted({int(g.worker) for g in games}),
                "reward_note": "rewards are the game's (the data's x4)", "transitions": len(states)}
        sets.append(TrajectorySet(f"human/{lay.name}/{sp}", arrays, prov))
    with ZooWriter(path) as w:
        for ts in sets:
            w.put_trajectories(ts)
    for ts in sets:
        console.print(f"{path}: {escape(ts.id)}: {ts.provenance['transitions']:,} transitions, "
                      f"{ts.provenance['games']} games, workers {ts.provenance['workers']}")


def _source_fields(prov: dict, stats: dict) -> dict:
    """An imported policy's provenance a user can check against the file they have (the source
    file's name and sha256) and its self-play standard error; nothing for other kinds."""
    if prov.get("kind") != "imported":
        return {}
    return {"source_file": prov.get("source_file"), "source_sha256": prov.get("source_sha256"),
            "self_play_return_stderr": (stats.get("sparse_return") or {}).get("stderr")}


def _list_rows(path: Path) -> list[dict]:
    from concordctl.teammates.store import Zoo

    rows = []
    with Zoo(path) as z:
        for i in z.ids():
            s = z.summary(i)
            prov, stats = s["provenance"], s["stats"]
            rows.append({"id": i, "kind": prov.get("kind"), "layout": prov.get("layout"),
                         "checkpoint": prov.get("checkpoint"),
                         "budget": None if prov.get("budget") is None else str(prov["budget"]),
                         "self_play_return": (stats.get("sparse_return") or {}).get("mean"),
                         "self_play_return_std": (stats.get("sparse_return") or {}).get("std"),
                         "win_rate": stats.get("win_rate"),
                         "encoding": s["encoding"], "architecture": s["architecture"]["class"],
                         "n_params": s["n_params"], **_source_fields(prov, stats)})
        for i in z.trajectory_ids():
            prov = z.trajectories(i).provenance
            rows.append({"id": i, "kind": "trajectories", "layout": prov.get("layout"), "checkpoint": None,
                         "self_play_return": None, "transitions": prov.get("transitions")})
    return rows


@app.command("list")
def list_zoo(zoo: Optional[Path] = typer.Option(None, "--zoo", help="Zoo file (default: the only zoo/*.h5)."),
             json_out: bool = typer.Option(False, "--json", help="Print one JSON array.")):
    """List the zoo's policies and trajectory sets."""
    path = resolve_zoo(zoo)
    rows = _list_rows(path)
    if json_out:
        print(json.dumps(rows, indent=2))
        return
    table = Table(title=f"{path}: {sum(r['kind'] != 'trajectories' for r in rows)} policies, "
                        f"{sum(r['kind'] == 'trajectories' for r in rows)} trajectory sets")
    for col in ("id", "kind", "layout", "checkpoint", "budget", "self-play return"):
        table.add_column(col, justify="right" if col == "self-play return" else "left", no_wrap=col == "id")
    for r in rows:
        ret = "" if not isinstance(r["self_play_return"], (int, float)) else f"{r['self_play_return']:.1f}"
        if isinstance(r.get("self_play_return_std"), (int, float)) and ret:
            ret += f" ± {r['self_play_return_std']:.1f}"
        if r["kind"] == "trajectories":  # provenance is free-form: 'transitions' may be missing
            ret = f"{r['transitions']:,} steps" if isinstance(r.get("transitions"), int) else ""
        elif isinstance(r.get("win_rate"), (int, float)):
            ret += f" (win rate {r['win_rate']:.2f})"
        table.add_row(escape(r["id"]), *(escape(str(r[k] or "")) for k in ("kind", "layout", "checkpoint")),
                      escape(str(r.get("budget") or "-")), ret)
    console.print(table)


@app.command("show")
def show(entry_id: str = typer.Argument(..., metavar="ID", help="Policy or trajectory-set id."),
         zoo: Optional[Path] = typer.Option(None, "--zoo", help="Zoo file (default: the only zoo/*.h5, else zoo/<the id's layout>.h5)."),
         json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")):
    """Show one entry of the zoo.

    Its architecture, encoding, provenance and statistics (or a trajectory set's arrays)."""
    from concordctl.teammates.store import Zoo

    path = resolve_zoo(zoo, entry_id)
    with Zoo(path) as z:
        if entry_id in z:
            rec = z.policy(entry_id)  # full check: digest, architecture, shapes
            doc = {"id": rec.id, "type": "policy", **{k: v for k, v in rec.records().items() if k != "id"},
                   "params": {k: list(v.shape) for k, v in rec.params.items()},
                   **{k: v for k, v in _source_fields(rec.provenance, rec.stats).items() if k.startswith("source")}}
        elif entry_id in z.trajectory_ids():
            ts = z.trajectories(entry_id)
            doc = {"id": ts.id, "type": "trajectories", "provenance": ts.provenance,
                   "arrays": {k: {"shape": list(v.shape), "dtype": str(v.dtype)} for k, v in ts.arrays.items()}}
        else:
            known = z.ids() + z.trajectory_ids()
            raise ConcordError(f"{path}: no policy or trajectory set {entry_id!r}; the zoo holds {len(known)}: "
                               f"{', '.join(known[:10])}{' ...' if len(known) > 10 else ''}")
    if json_out:
        print(json.dumps(doc, indent=2))
    else:
        console.print_json(json.dumps(doc))
        proto = (doc.get("stats") or {}).get("carroll_protocol")
        if proto:
            console.print(carroll_table(doc["provenance"].get("layout", ""), proto))


@app.command("rm")
def rm(entry_id: str = typer.Argument(..., metavar="ID", help="Policy or trajectory-set id."),
       zoo: Optional[Path] = typer.Option(None, "--zoo", help="Zoo file (default: the only zoo/*.h5, else zoo/<the id's layout>.h5).")):
    """Remove one entry from the zoo."""
    from concordctl.teammates.store import ZooWriter

    path = resolve_zoo(zoo, entry_id)
    with ZooWriter(path) as w:
        w.remove(entry_id)
    console.print(f"{path}: removed {escape(entry_id)}")


def _writable_zoo(path: Path) -> Path:
    """A zoo file to be written, checked before the work (its folder writable, itself no folder)."""
    from concordctl.fileio import ensure_writable_file
    from concordctl.teammates.store import Zoo

    ensure_writable_file(path, "--zoo")
    if path.exists() or path.is_symlink():
        Zoo(path).close()  # a file there that is not a readable zoo is refused now, not after the work
    return path


@app.command("crossplay")
def crossplay(zoo: Optional[Path] = typer.Option(None, "--zoo", help="Zoo file (default: the only zoo/*.h5, else zoo/<the --ids' layout>.h5)."),
              ids: Optional[str] = typer.Option(None, help="Comma-separated ids or patterns (default: every policy)."),
              episodes: int = typer.Option(8, min=1, max=256, help="Episodes per ordered pair."),
              seed: int = typer.Option(0, **limits.SEED),
              out_dir: Optional[Path] = typer.Option(None, help="Folder for crossplay.csv / .png "
                                                                "(default results/zoo/<layout>/)."),
              json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")):
    """Cross-play every ordered pair of members: a CSV and a heatmap.

    The mean sparse return of every ordered pair of members (row: chef 1's member, column: chef 2's),
    all pairs in one batch; writes a CSV and a seaborn heatmap."""
    from concordctl.zoo.analysis import crossplay as run_crossplay

    res = run_crossplay(resolve_zoo(zoo, ids), ids, episodes, seed, out_dir, max_games=limits.ENVS["max"])
    if json_out:
        print(json.dumps(res.to_json()))
        return
    table = Table(title=f"Cross-play on {res.layout}: mean sparse return over {episodes} episodes (row: chef 1)")
    table.add_column("")
    for j in range(len(res.ids)):
        table.add_column(str(j), justify="right")
    for i, name in enumerate(res.ids):
        table.add_row(f"{i} {escape(name)}", *[f"{v:.0f}" for v in res.mean[i]])
    console.print(table)
    console.print(f"wrote {res.csv} and {res.png}")


@app.command("diversity")
def diversity(zoo: Optional[Path] = typer.Option(None, "--zoo", help="Zoo file (default: the only zoo/*.h5, else zoo/<the --ids' layout>.h5)."),
              ids: Optional[str] = typer.Option(None, help="Comma-separated ids or patterns (default: every policy)."),
              episodes: int = typer.Option(8, min=2, max=256, help="Self-play episodes per member."),
              seed: int = typer.Option(0, **limits.SEED),
              out_dir: Optional[Path] = typer.Option(None, help="Folder for diversity.csv / .png "
                                                                "(default results/zoo/<layout>/)."),
              json_out: bool = typer.Option(False, "--json", help="Print one JSON object.")):
    """t-SNE of the members' action distributions in self-play (Fig. 11).

    Each member's per-episode action distribution in self-play, one point per episode and chef,
    coloured by member (the paper's Fig. 11); writes the coordinates as CSV and a PNG."""
    from concordctl.zoo.analysis import diversity as run_diversity

    res = run_diversity(resolve_zoo(zoo, ids), ids, episodes, seed, out_dir)
    if json_out:
        print(json.dumps(res.to_json()))
        return
    console.print(f"{res.points} points ({episodes} episodes x 2 chefs x {len(res.ids)} members); nearest neighbour "
                  f"from the same member: {res.nearest_neighbour_same_member:.0%}")
    console.print(f"wrote {res.csv} and {res.png}")
