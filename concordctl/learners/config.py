"""Hyper-parameters of the learners: the paper's Table 1 where it gives them, DOP's otherwise.

Overrides come from a stream spec's ``learner:`` mapping and from ``--set key=value`` on the
command line; an unknown key or a value of the wrong type is an error naming where it came from.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import asdict, dataclass, fields
from typing import Any

from concordctl.errors import ConcordError


@dataclass
class LearnerConfig:
    # DOP core (Table 1 and DOP's defaults)
    gamma: float = 0.99
    lr_actor: float = 5e-4  # RMSprop
    lr_critic: float = 1e-4  # RMSprop
    rms_alpha: float = 0.99
    rms_eps: float = 1e-5
    grad_clip: float = 20.0
    batch_episodes: int = 32  # episodes per learning batch (Table 1)
    rollout_batches: int = 2  # batches rolled out together (64 envs at once halve the per-step overhead)
    minibatches: int = 8  # each batch's episodes are learned from in this many critic steps
    actor_minibatches: int = 8  # and this many actor steps, each on a share of the episodes' pieces of
    actor_chunk: int = 50  # this many steps (truncated back-propagation through time, from the GRU state
    # the current actor reaches at each piece's start)
    updates_per_batch: int = 1  # passes over the batch's minibatches
    entropy_coef: float = 0.01  # entropy bonus for the actor (DOP has none; without it the short runs
    # this machine affords collapse onto one action before the critic has learned anything)
    entropy_form: str = "entropy"  # the bonus: entropy (of the mixed policy) or uniform (minus the
    # cross-entropy of the uniform distribution to the policy, whose gradient revives an action the
    # policy has dropped; docs/learners.md)
    buffer_episodes: int = 5000  # off-policy buffer (cleared when the teammate changes)
    off_policy: bool = True  # tree-backup critic updates on replayed episodes
    epsilon_start: float = 0.5
    epsilon_end: float = 0.05
    epsilon_steps: int = 500_000  # linear decay, restarted for every teammate
    td_lambda: float = 0.8
    tb_lambda: float = 0.93
    tb_steps: int = 5
    target_update_episodes: int = 200  # in episodes, as PyMARL counts it (DOP uses 600 with far more updates)
    actor_hidden: int = 64
    critic_hidden: int = 256
    lr_anneal: bool = False  # decay every optimiser's rate linearly to 0 over each teammate's steps, so a
    # teammate's last updates are small (docs/learners.md)
    critic_reset: bool = False  # a fresh critic (and target) for every teammate after the first, so the last
    # teammate's values do not steer the actor (docs/learners.md); not for Oracle, whose stages repeat
    critic_task_input: bool = False  # Oracle: the critic also sees the teammate's one-hot, as its actor does,
    # so one critic can value two teammates whose best responses conflict (docs/learners.md)
    oracle_actor: str = "shared"  # Oracle's actor: shared (one actor, told the teammate by a one-hot input) or
    # heads (one trunk, an output layer per teammate) or per_teammate (an actor of its own for every teammate);
    # all of them trained together
    oracle_critic: str = "shared"  # Oracle's critic: shared by all teammates, or per_teammate (a critic of its own
    # for every teammate, with its own optimiser statistics; docs/learners.md)
    human_critic: bool = True  # individual Q's for the teammates in the decomposed critic
    reward_scale: float = 0.1  # the critic learns values of reward * reward_scale (a soup is 20 points)
    shaped_weight: float = 1.0  # training reward = sparse + shaped_weight * the AI agents' shaped reward
    # Concord
    emb_dim: int = 32
    hyper_hidden: int = 20
    lr_hyper: float = 1e-3  # Adam, hyper-network and embeddings
    lr_embedding: float = 0.0  # the embeddings' own Adam rate; 0: lr_hyper (the paper: one rate for both)
    beta_reg: float = 2.0
    embedding_init: str = "random"  # a new teammate's embedding: random (N(0, 1)) or previous (the last one's,
    embedding_init_noise: float = 0.5  # plus this much noise), so that its actor starts as the last one
    reg_sample: int = 4  # earlier teammates in each step's estimate of the regulariser's sum
    reg_step: str = "joint"  # joint: one Adam step on actor loss + regulariser (the paper); separate: the
    # actor loss's Adam step, then the regulariser's own Adam step (docs/learners.md)
    recognition_probe: str = "actor"  # how the agent plays the episodes the recogniser reads, in its buffer and
    # at test: actor (its own actor in the buffer, the mean embedding's at test) or random (uniform
    # random actions in both, so test episodes look like the training ones; docs/learners.md)
    recogniser_hidden: int = 64
    recogniser_dropout: float = 0.3
    recogniser_lambda: float = 0.994
    recogniser_lr: float = 1e-3
    recogniser_train_episodes: int = 32
    recogniser_val_episodes: int = 4
    recogniser_epochs: int = 100  # at most this many Adam steps, one per epoch
    recogniser_batch_episodes: int = 64  # an epoch's training episodes: all while they are at most this many,
    # else this many drawn afresh each epoch, as many of every teammate (so its cost stays flat as teammates add up)
    recogniser_patience: int = 20  # stop after this many epochs without a better validation loss (0: never)
    # online EWC
    ewc_lambda: float = 1000.0
    ewc_gamma: float = 0.99
    ewc_batches: int = 4
    # CLEAR
    clear_replay_episodes: int = 64  # kept per teammate
    clear_replay_fraction: float = 0.5
    clear_clone_weight: float = 1.0
    # machinery
    threads: int = 0  # torch threads; 0: as many as the machine has cores, at most 2 (resolved in config.json)
    bf16: str = "auto"  # the critic trunk's matmuls in bfloat16: true, false, or auto (where the CPU has it);
    # a run's config.json records the resolved value

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any], where: str) -> "LearnerConfig":
        cfg = cls()
        cfg.update(overrides, where)
        return cfg

    def update(self, overrides: dict[str, Any], where: str) -> None:
        known = {f.name: f for f in fields(self)}
        for key, value in overrides.items():
            if key not in known:
                raise ConcordError(f"{where}: unknown learner setting {key!r}; allowed: {', '.join(sorted(known))}")
            setattr(self, key, _coerce(value, type(getattr(self, key)), f"{where}: learner setting {key!r}"))
        self.validate(where)

    def resolved(self) -> "LearnerConfig":
        """A copy with ``bf16: auto`` decided for this machine."""
        from dataclasses import replace

        from concordctl.learners.nets import cpu_has_bf16

        out = replace(self, bf16=str(cpu_has_bf16()).lower()) if self.bf16 == "auto" else self
        if out.threads == 0:
            out = replace(out, threads=max(1, min(2, os.cpu_count() or 1)))
        return out

    def validate(self, where: str) -> None:
        if self.threads < 0:
            raise ConcordError(f"{where}: learner setting 'threads' must be 0 (automatic) or positive, got {self.threads}")
        if self.embedding_init not in ("random", "previous"):
            raise ConcordError(f"{where}: learner setting 'embedding_init' must be random or previous, got "
                               f"{self.embedding_init!r}")
        if self.recognition_probe not in ("actor", "random"):
            raise ConcordError(f"{where}: learner setting 'recognition_probe' must be actor or random, got "
                               f"{self.recognition_probe!r}")
        if self.entropy_form not in ("entropy", "uniform"):
            raise ConcordError(f"{where}: learner setting 'entropy_form' must be entropy or uniform, got "
                               f"{self.entropy_form!r}")
        if self.oracle_actor not in ("shared", "heads", "per_teammate"):
            raise ConcordError(f"{where}: learner setting 'oracle_actor' must be shared, heads or per_teammate, got "
                               f"{self.oracle_actor!r}")
        if self.oracle_critic not in ("shared", "per_teammate"):
            raise ConcordError(f"{where}: learner setting 'oracle_critic' must be shared or per_teammate, got "
                               f"{self.oracle_critic!r}")
        if self.reg_step not in ("joint", "separate"):
            raise ConcordError(f"{where}: learner setting 'reg_step' must be joint or separate, got {self.reg_step!r}")
        if self.bf16 not in ("auto", "true", "false"):
            raise ConcordError(f"{where}: learner setting 'bf16' must be auto, true or false, got {self.bf16!r}")
        if isinstance(self.lr_embedding, (int, float)) and self.lr_embedding < 0:
            raise ConcordError(f"{where}: learner setting 'lr_embedding' must be 0 (the hyper-network's rate) or "
                               f"positive, got {self.lr_embedding}")
        for key in RANGES:
            check_range(key, getattr(self, key), where)


# The allowed range of every numeric setting: (low, high, low included, high included). The bounds
# are what the learners can use (a rate of 0 learns nothing, a probability lies in [0, 1]) and, for
# sizes, what fits in memory (a buffer of 10^9 episodes would not); NaN and infinities never pass.
_P = (0.0, 1.0, False, True)  # a learning rate: (0, 1]
_UNIT = (0.0, 1.0, True, True)  # a probability or a discount: [0, 1]
_NONNEG = (0.0, 1e9, True, True)  # a weight: [0, 1e9]


def _size(high: int) -> tuple[int, int, bool, bool]:
    return (1, high, True, True)


RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "gamma": _UNIT, "lr_actor": _P, "lr_critic": _P, "rms_alpha": (0.0, 1.0, True, False), "rms_eps": (0.0, 1.0, False, True),
    "grad_clip": (0.0, 1e9, False, True), "batch_episodes": _size(4096), "rollout_batches": _size(64),
    "minibatches": _size(4096), "actor_minibatches": _size(4096), "actor_chunk": _size(100_000),
    "updates_per_batch": _size(100), "entropy_coef": _NONNEG, "buffer_episodes": _size(100_000),
    "epsilon_start": _UNIT, "epsilon_end": _UNIT, "epsilon_steps": (0, 10**12, True, True), "td_lambda": _UNIT,
    "tb_lambda": _UNIT, "tb_steps": _size(1000), "target_update_episodes": _size(10**9), "actor_hidden": _size(4096),
    "critic_hidden": _size(4096), "reward_scale": (0.0, 1e6, False, True), "shaped_weight": _NONNEG,
    "emb_dim": _size(1024), "hyper_hidden": _size(4096), "lr_hyper": _P, "lr_embedding": (0.0, 1.0, True, True),
    "beta_reg": _NONNEG, "embedding_init_noise": _NONNEG, "reg_sample": _size(10_000), "recogniser_hidden": _size(4096),
    "recogniser_dropout": (0.0, 1.0, True, False), "recogniser_lambda": _UNIT, "recogniser_lr": _P,
    "recogniser_train_episodes": _size(100_000), "recogniser_val_episodes": (0, 100_000, True, True),
    "recogniser_epochs": _size(100_000), "recogniser_batch_episodes": (0, 100_000, True, True),
    "recogniser_patience": (0, 100_000, True, True), "ewc_lambda": _NONNEG, "ewc_gamma": _UNIT, "ewc_batches": _size(10_000),
    "clear_replay_episodes": _size(100_000), "clear_replay_fraction": _UNIT, "clear_clone_weight": _NONNEG,
    "threads": (0, 1024, True, True),
}


def describe_range(key: str) -> str:
    """``a number in (0, 1]``, ``an integer from 1 to 4096``."""
    lo, hi, lo_in, hi_in = RANGES[key]
    if isinstance(getattr(LearnerConfig, key), int) and not isinstance(getattr(LearnerConfig, key), bool):
        return f"an integer from {lo:,} to {hi:,}"
    return f"a number in {'[' if lo_in else '('}{lo:g}, {hi:g}{']' if hi_in else ')'}"


def check_range(key: str, value: Any, where: str) -> None:
    """ConcordError naming ``where``, the setting, its value and its allowed range when ``value`` is
    outside it (or not finite)."""
    lo, hi, lo_in, hi_in = RANGES[key]
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) \
        and (lo <= value if lo_in else lo < value) and (value <= hi if hi_in else value < hi)
    if not ok:
        raise ConcordError(f"{where}: learner setting {key!r} must be {describe_range(key)}, got {value!r}")


# Settings only some learners read; every other setting is read by all of them.
_CONCORD = {"emb_dim", "hyper_hidden", "lr_hyper", "lr_embedding", "beta_reg", "embedding_init", "embedding_init_noise", "reg_sample",
            "reg_step", "recognition_probe", "recogniser_hidden", "recogniser_dropout", "recogniser_lambda",
            "recogniser_lr", "recogniser_train_episodes", "recogniser_val_episodes", "recogniser_epochs",
            "recogniser_batch_episodes", "recogniser_patience"}
ALGO_SETTINGS: dict[str, set[str]] = {
    "oracle": {"oracle_actor", "oracle_critic", "critic_task_input"},
    "concord": _CONCORD, "concord-id": _CONCORD,
    "ewc": {"ewc_lambda", "ewc_gamma", "ewc_batches"},
    "clear": {"clear_replay_episodes", "clear_replay_fraction", "clear_clone_weight"},
}


def settings_read_by(algo: str, settings: dict[str, Any]) -> dict[str, Any]:
    """The learner ``settings`` (a config.json's ``learner`` record) that ``algo`` reads, with the
    settings the record lacks at their defaults: a record written before a setting existed was
    trained as its default behaves, since a new setting's default keeps the old behaviour."""
    others = set().union(*(keys for a, keys in ALGO_SETTINGS.items() if a != algo)) - ALGO_SETTINGS.get(algo, set())
    full = {**LearnerConfig().to_dict(), **settings}
    return {k: v for k, v in full.items() if k not in others}


def _coerce(value: Any, kind: type, where: str) -> Any:
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        raise ConcordError(f"{where} must be true or false, got {value!r}")
    if kind is int:
        if isinstance(value, bool):
            raise ConcordError(f"{where} must be an integer, got {value!r}")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value) if abs(value) <= 10**15 else value  # a huge one is left for the range check to name
        if isinstance(value, str):
            from concordctl.learners.budget import parse_steps

            text = value.strip().replace("_", "")
            if re.fullmatch(r"[+-]?\d{1,30}", text):  # a plain integer, of any sign (the range check follows)
                return int(text)
            try:
                return parse_steps(value, maximum=10**15)  # 200k, 1.5M: parsed as an integer, never a float
            except ValueError:
                pass
        raise ConcordError(f"{where} must be an integer, got {value!r}")
    if kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise ConcordError(f"{where} must be a number, got {value!r}")
    if kind is str:
        if isinstance(value, bool):
            return str(value).lower()
        return str(value)
    return value


def parse_set(items: list[str]) -> dict[str, str]:
    """``--set key=value`` pairs from the command line."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ConcordError(f"--set {item!r}: write key=value, e.g. --set beta_reg=1.0")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out
