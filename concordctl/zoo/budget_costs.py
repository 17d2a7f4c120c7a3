"""What each ``zoo build --budget`` costs, without importing torch (for help texts and hints).

The env steps per member mirror :data:`concordctl.zoo.ppo.BUDGETS` (a test keeps them equal); the
rates are measured (docs/zoo.md): ``zoo build --layout coordination_ring --mep 8 --hsp 4 --budget
default --jobs 2`` on a 2-core AMD EPYC without bfloat16, nothing else running, took 34 min 13 s,
MEP at 16,275 env steps/s and HSP at 18,611 (learning included), each stage in its own process.
"""

from __future__ import annotations

STEPS_PER_MEMBER = {"quick": 160_000, "default": 4_000_000, "paper": 10_000_000}
BUDGET_NOTES = {
    "quick": "for tests only: some members score 0 in self-play",
    "default": "what the paper's streams need",
    "paper": "2.5x the default's steps",
}
MEP_STEPS_PER_S = 16_275
HSP_STEPS_PER_S = 18_611
MEASURED_ON = "a 2-core AMD EPYC without bfloat16"
# `zoo build --layout cramped_room --bc-human --bc-groups 4 --budget default`: 6 min 51 s there
# (docs/results.md); the five layouts' BC builds took 4-12 min each beside other work (docs/zoo.md)
BC_DURATION = "about 7 min"
# checkpoint evaluations and writing, on top of the training (34 min 13 s measured against 33 min trained)
OVERHEAD = 1.04


def steps_per_member(budget: str) -> int | None:
    """Env steps of one MEP member or HSP pair for a budget name or a number; None if unknown."""
    if budget in STEPS_PER_MEMBER:
        return STEPS_PER_MEMBER[budget]
    from concordctl.learners.budget import parse_steps

    try:
        return parse_steps(budget)
    except ValueError:
        return None


def build_seconds(mep: int, hsp: int, budget: str, hsp_candidates: int | None = None, jobs: int = 2) -> float | None:
    """Expected wall-clock seconds of a ``zoo build`` of ``mep`` members and ``hsp`` kept HSP policies
    (``2 * hsp`` candidate pairs by default) at the measured rates; None for an unknown budget."""
    steps = steps_per_member(budget)
    if steps is None:
        return None
    mep_s = mep * steps / MEP_STEPS_PER_S
    hsp_s = (hsp_candidates or 2 * hsp) * steps / HSP_STEPS_PER_S if hsp else 0.0
    both = max(mep_s, hsp_s) if jobs > 1 else mep_s + hsp_s
    return both * OVERHEAD


def duration(seconds: float) -> str:
    """``"about 34 min"``, ``"about 1 h 10 min"``, ``"about 40 s"``."""
    if seconds < 90:
        return f"about {max(10, round(seconds, -1)):.0f} s"
    minutes = round(seconds / 60)
    if minutes < 60:
        return f"about {minutes} min"
    return f"about {minutes // 60} h {minutes % 60} min"


def budget_help() -> str:
    """What each budget costs, for ``zoo build --help``."""
    default = duration(build_seconds(8, 4, "default")).replace("about ", "")
    paper = duration(build_seconds(8, 4, "paper"))
    return (f"quick: {STEPS_PER_MEMBER['quick'] // 1000}k env steps a member, minutes, {BUDGET_NOTES['quick']}; "
            f"default: {STEPS_PER_MEMBER['default'] // 10**6}M, {BUDGET_NOTES['default']} (--mep 8 --hsp 4 on "
            f"coordination_ring: {default} on {MEASURED_ON}, both stages at once); paper: "
            f"{STEPS_PER_MEMBER['paper'] // 10**6}M, {paper} estimated from that; or a number of env steps a "
            "member (500000, 500k).")
