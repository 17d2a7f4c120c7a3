"""The continual learners: their pieces against hand computations, and every learner end to end
from the command line on a tiny stream (train, checkpoints, resume, evaluation matrix)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from concordctl.cli.main import app
from concordctl.learners.concord import Concord
from concordctl.learners.registry import LEARNERS
from concordctl.learners.registry import LearnerConfig, settings_read_by
from concordctl.learners.core import EpisodeBuffer, StepContext, td_lambda_targets, tree_backup_targets
from concordctl.learners.nets import DecomposedCritic, HyperActor, actor_sequence, actor_step
from concordctl.runs.run import prepare_run, train
from concordctl.streams import load_stream
from concordctl.teammates.policies import CategoricalPolicy, to_arrays
from concordctl.teammates.store import PolicyRecord, ZooWriter

ALGOS = ["vanilla", "ewc", "clear", "oracle", "concord", "concord-id", "l2", "mas", "agem"]
from conftest import TINY_LEARNER  # noqa: E402  (the learners' settings for tiny test runs)


def _policy(layout: str, name: str, logits) -> PolicyRecord:
    net = CategoricalPolicy(logits=logits)
    return PolicyRecord(id=f"{layout}/{name}/final", architecture=net.architecture(), encoding="lossless",
                        params=to_arrays(net), provenance={"kind": "scripted", "layout": layout, "checkpoint": "final"})


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A zoo of two behaviourally different scripted teammates and a 2-task stream (horizon 20)."""
    d = tmp_path_factory.mktemp("learners")
    with ZooWriter(d / "cramped_room.h5") as w:
        w.put(_policy("cramped_room", "mover", [2.0, 2.0, 2.0, 2.0, -2.0, 0.0]))
        w.put(_policy("cramped_room", "sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0]))
    spec = {
        "name": "tiny", "env": {"family": "overcooked", "layout": "cramped_room", "horizon": 20},
        "zoo": str(d / "cramped_room.h5"),
        "teammates": ["cramped_room/mover/final", "cramped_room/sitter/final"],
        "steps_per_teammate": 160, "eval": {"test_episodes": 2, "recognition_episodes": 2},
        "learner": TINY_LEARNER,
    }
    import yaml

    (d / "tiny.yaml").write_text(yaml.safe_dump(spec))
    return d


def _cli(*args: str):
    return CliRunner().invoke(app, list(args))


def _weights(run: Path, task: int) -> dict[str, np.ndarray]:
    with np.load(run / "checkpoints" / f"task-{task:02d}" / "weights.npz", allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def _curves(run: Path) -> list[dict]:
    return [{k: v for k, v in json.loads(l).items() if k != "steps_per_s"}
            for l in (run / "curves.jsonl").read_text().splitlines()]


# ------------------------------------------------------------------ pieces
def test_td_lambda_targets_by_hand():
    r = torch.tensor([[1.0], [0.0], [2.0]])
    q = torch.tensor([[5.0], [3.0], [4.0]])
    g, lam = 0.9, 0.5
    y2 = 2.0
    y1 = 0.0 + g * ((1 - lam) * 4.0 + lam * y2)
    y0 = 1.0 + g * ((1 - lam) * 3.0 + lam * y1)
    assert torch.allclose(td_lambda_targets(r, q, g, lam)[:, 0], torch.tensor([y0, y1, y2]))


def test_tree_backup_targets_by_hand():
    r = torch.tensor([[1.0], [0.0], [2.0]])
    q = torch.tensor([[5.0], [3.0], [4.0]])  # Q'(s_t, a_t)
    v = torch.tensor([[4.0], [2.5], [3.0]])  # E_pi Q'(s_t, .)
    c = torch.tensor([[0.3], [0.6], [0.5]])
    g = 0.9
    d = [1.0 + g * 2.5 - 5.0, 0.0 + g * 3.0 - 3.0, 2.0 - 4.0]  # the episode ends after the last step
    want = [5.0 + d[0] + g * 0.6 * d[1] + g * 0.6 * g * 0.5 * d[2], 3.0 + d[1] + g * 0.5 * d[2], 4.0 + d[2]]
    assert torch.allclose(tree_backup_targets(r, q, v, c, g, 5)[:, 0], torch.tensor(want))
    # one step: plain expected-SARSA targets
    one = tree_backup_targets(r, q, v, c, g, 1)[:, 0]
    assert torch.allclose(one, torch.tensor([1.0 + g * 2.5, 0.0 + g * 3.0, 2.0]))


def test_critic_weights_are_non_negative_and_q_tot_is_their_mix():
    torch.manual_seed(0)
    critic = DecomposedCritic(state_dim=12, n_agents=3, n_actions=6, hidden=16)
    for p in critic.parameters():
        torch.nn.init.normal_(p, std=2.0)  # any weights at all
    s = torch.randn(50, 12)
    q, k, b = critic(s)
    assert q.shape == (50, 3, 6) and k.shape == (50, 3) and b.shape == (50,)
    assert (k >= 0).all() and (k > 0).any()


@pytest.mark.parametrize("shared", [True, False])
def test_generated_actor_step_matches_sequence(shared):
    g = torch.Generator().manual_seed(1)
    hyper = HyperActor(in_dim=9, hidden=8, n_actions=6, emb_dim=4, hyper_hidden=5, generator=g)
    z = torch.randn(4, generator=g)
    x = torch.randn(7, 3, 9, generator=g)
    seq = actor_sequence(hyper.params(z), x)
    params = hyper.params(z) if shared else hyper.params(z.expand(3, 4))  # one actor per row
    h = torch.zeros(3, 8)
    steps = []
    for t in range(7):
        logits, h = actor_step(params, x[t], h)
        steps.append(logits)
    assert torch.allclose(torch.stack(steps), seq, atol=1e-5)


def test_regulariser_is_zero_for_the_current_hypernetwork_and_grows_when_it_moves():
    cfg = LearnerConfig(critic_hidden=16)
    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    c = Concord(cfg, info, n_tasks=3, seed=0)
    c.before_task(0)
    assert c.extra_loss(None) is None  # nothing to remember at the first teammate
    c.before_task(2)
    assert c.extra_loss(None).item() == 0.0
    with torch.no_grad():
        for p in c.hyper.parameters():
            p.add_(0.01)
    assert c.extra_loss(None).item() > 0.0


@pytest.mark.parametrize("algo, L", [("vanilla", 5), ("concord", 4), ("oracle", 20)])
def test_actor_pieces_start_from_the_states_the_whole_episode_reaches(algo, L):
    """Truncated BPTT: every piece, started from the GRU state the actor has there, gives exactly the
    policy of the whole-episode pass."""
    cfg = LearnerConfig(critic_hidden=8)
    info = {"obs_dim": 7, "state_dim": 7, "n_ai": 2, "n_teammates": 1, "n_actions": 6}
    learner = LEARNERS[algo](cfg, info, n_tasks=3, seed=1)
    learner.before_task(1)
    g = torch.Generator().manual_seed(0)
    T, B = 20, 3
    obs = torch.randn(T, B, 2, 7, generator=g)
    actions = torch.randint(0, 6, (T, B, 3), generator=g)
    members = np.array([0, 1, 2])
    with torch.no_grad():
        whole = learner._policy(obs, actions[..., :2], members, 0.0, learner.actor_params(1))  # [T, B, 2, 6]
        xc, h0, cols = learner.piece_inputs(obs, actions, members, L)
        pieces = torch.softmax(actor_sequence(learner.actor_params(1), xc, h0, cols), -1)
    C = T // L
    assert xc.shape == (L, C * B * 2, xc.shape[-1]) and h0.shape == (C * B * 2, cfg.actor_hidden)
    want = learner._chunks(whole, T, L).reshape(L, C * B * 2, 6)
    assert torch.allclose(pieces, want, atol=1e-5)


@pytest.mark.parametrize("algo", ["vanilla", "concord", "oracle"])
def test_critic_reset_gives_a_fresh_critic_for_later_teammates_only(algo):
    """``critic_reset``: from the second teammate on, a new critic (and target) drawn for (seed, task),
    so a resumed run gets the same one; the first teammate and Oracle's stages keep theirs."""
    info = {"obs_dim": 7, "state_dim": 7, "n_ai": 1, "n_teammates": 1, "n_actions": 6}

    def critic_after(reset: bool, tasks: list[int]) -> dict:
        """The critic at the start of the last of ``tasks`` (checked equal to the target there)."""
        learner = LEARNERS[algo](LearnerConfig(critic_hidden=8, critic_reset=reset), info, n_tasks=3, seed=1)
        for i, t in enumerate(tasks):
            if i:
                with torch.no_grad():  # stands for what the critic learned on the last teammate
                    for p in learner.critic.parameters():
                        p.add_(0.5)
            learner.before_task(t)
        got = {k: v.clone() for k, v in learner.critic.state_dict().items()}
        assert all(torch.equal(learner.target.state_dict()[k], v) for k, v in got.items())
        return got, learner

    kept, _ = critic_after(False, [0, 1])
    fresh, learner = critic_after(True, [0, 1])
    if algo == "oracle":
        assert all(torch.equal(kept[k], fresh[k]) for k in kept)
    else:
        assert not any(torch.equal(kept[k], fresh[k]) for k in kept if kept[k].dtype.is_floating_point)
        again, _ = critic_after(True, [0, 1])
        assert all(torch.equal(again[k], fresh[k]) for k in again)
    first, _ = critic_after(True, [0])
    first_kept, _ = critic_after(False, [0])
    assert all(torch.equal(first[k], first_kept[k]) for k in first)


@pytest.mark.parametrize("algo", ["vanilla", "concord"])
def test_lr_anneal_scales_every_optimiser_from_its_start_rate(algo):
    info = {"obs_dim": 7, "state_dim": 7, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    cfg = LearnerConfig(critic_hidden=8, lr_anneal=True, lr_actor=4e-4, lr_critic=2e-4, lr_hyper=1e-4)
    learner = LEARNERS[algo](cfg, info, n_tasks=2, seed=0)
    learner.before_task(0)
    start = {"critic": 2e-4, "actor": 1e-4 if algo == "concord" else 4e-4}
    for frac in (1.0, 0.5, 0.25, 0.0, -0.1):
        learner.anneal(frac)
        for name, opt in (("critic", learner.opt_critic), ("actor", learner.opt_actor)):
            assert all(g["lr"] == pytest.approx(start[name] * max(frac, 0.0)) for g in opt.param_groups)
    learner.before_task(1)  # a new teammate starts from the configured rates again
    learner.anneal(0.5)
    assert learner.opt_critic.param_groups[0]["lr"] == pytest.approx(1e-4)
    off = LEARNERS[algo](LearnerConfig(critic_hidden=8), info, n_tasks=2, seed=0)
    off.before_task(0)
    off.anneal(0.1)
    assert off.opt_critic.param_groups[0]["lr"] == pytest.approx(LearnerConfig().lr_critic)


def test_reg_step_separate_gives_the_regulariser_its_own_adam_that_pulls_back():
    """``reg_step: separate``: the regulariser has an Adam of its own over the hyper-network (none at
    the default, joint), annealed with the others; its step brings the earlier teammates' generated
    actors back towards the ones remembered."""
    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    joint = Concord(LearnerConfig(critic_hidden=8), info, n_tasks=3, seed=0)
    joint.before_task(1)
    assert joint.opt_extra is None
    c = Concord(LearnerConfig(critic_hidden=8, reg_step="separate", lr_anneal=True, lr_hyper=1e-3), info, n_tasks=3,
                seed=0)
    c.before_task(0)
    ctx = StepContext(None, 0, list(c.hyper.parameters()))
    assert c.extra_step(ctx) is None  # nothing to remember at the first teammate
    c.before_task(2)
    assert isinstance(c.opt_extra, torch.optim.Adam)
    assert {id(p) for g in c.opt_extra.param_groups for p in g["params"]} == {id(p) for p in c.hyper.parameters()}
    c.anneal(0.5)
    assert c.opt_extra.param_groups[0]["lr"] == pytest.approx(5e-4)
    c.anneal(1.0)
    with torch.no_grad():
        for p in c.hyper.parameters():
            p.add_(0.01 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    z = c.embeddings.detach().clone()
    losses = [c.extra_step(ctx).item() for _ in range(20)]
    assert losses[0] > 0 and losses[-1] < 0.5 * losses[0]
    with pytest.raises(Exception, match="'reg_step' must be joint or separate, got 'both'"):
        LearnerConfig.from_overrides({"reg_step": "both"}, "test")
    assert torch.equal(c.embeddings.detach(), z)  # the embeddings are the regulariser's fixed inputs
    for setting in (LEARNERS["vanilla"], LEARNERS["ewc"]):
        other = setting(LearnerConfig(critic_hidden=8, reg_step="separate"), info, n_tasks=3, seed=0)
        other.before_task(1)
        assert other.opt_extra is None  # EWC's penalty stays in its actor step


def test_critic_task_input_tells_oracles_critic_the_teammate(tiny, tmp_path):
    """``critic_task_input``: Oracle's critic reads the state and the teammate's one-hot (the other
    learners, which are not told the teammate in training, ignore the setting); a run with it trains
    and evaluates."""
    info = {"obs_dim": 7, "state_dim": 7, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    cfg = LearnerConfig(critic_hidden=8, critic_task_input=True)
    oracle = LEARNERS["oracle"](cfg, info, n_tasks=3, seed=0)
    state = torch.randn(5, 4, 7)
    x = oracle.critic_state(state, np.array([0, 2, 1, 2]))
    assert x.shape == (5, 4, 10) and torch.equal(x[..., :7], state)
    assert torch.equal(x[3, :, 7:], torch.eye(3)[[0, 2, 1, 2]])
    q, k, b = oracle.critic(x)  # the critic is built for the wider input
    assert q.shape[:2] == (5, 4)
    plain = LEARNERS["oracle"](LearnerConfig(critic_hidden=8), info, n_tasks=3, seed=0)
    assert plain.critic_state(state, np.array([0, 2, 1, 2])) is state
    for algo in ("vanilla", "concord"):
        assert LEARNERS[algo](cfg, info, n_tasks=3, seed=0).critic_state(state, np.zeros(4, int)) is state
    run = tmp_path / "oracle_cti"
    assert _cli("train", "--stream", str(tiny / "tiny.yaml"), "--algo", "oracle", "--out", str(run), "--quiet",
                "--set", "critic_task_input=true").exit_code == 0
    assert json.loads((run / "config.json").read_text())["learner"]["critic_task_input"] is True
    assert _cli("eval", "matrix", "--run", str(run), "--json").exit_code == 0


def test_oracle_per_teammate_actor_learns_only_from_its_teammates_episodes(tiny):
    """``oracle_actor: per_teammate``: every teammate has its own actor; a batch's episodes teach
    the actor of the teammate who played them (an actor whose teammate is absent is untouched),
    each env plays with its teammate's actor, and an outside teammate's episodes go to the
    stream teammates' actors in turn."""
    info = {"obs_dim": 7, "state_dim": 7, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    cfg = LearnerConfig(critic_hidden=8, oracle_actor="per_teammate", batch_episodes=4, minibatches=2)
    oracle = LEARNERS["oracle"](cfg, info, n_tasks=3, seed=0)
    assert oracle.extra_dim() == 0 and oracle.actor_extra(np.array([0, 1])) is None
    with pytest.raises(Exception, match="test: learner setting 'oracle_actor' must be shared, heads or per_teammate"):
        LearnerConfig.from_overrides({"oracle_actor": "each"}, "test")
    p0, p1 = oracle.actor_params(0), oracle.actor_params(1)
    assert not torch.equal(p0["fc1.weight"], p1["fc1.weight"])  # initialised apart
    groups = oracle.actor_groups(np.array([2, 0, 2, 0]))
    assert [(t, i.tolist()) for t, i in groups] == [(0, [1, 3]), (2, [0, 2])]
    stacked = oracle.rollout_params(np.array([2, 0, 1]))
    for b, t in enumerate([2, 0, 1]):
        for k, v in oracle.actor_params(t).items():
            assert torch.equal(stacked[k][b], v)
    params, extra = oracle.test_inputs(np.array([0, 1, 2, 3, 3, 3, 3]))  # player 3 is outside the stream
    assert extra is None
    for b, t in enumerate([0, 1, 2, 0, 1, 2, 0]):
        assert torch.equal(params["fc2.weight"][b], oracle.actor_params(t)["fc2.weight"])
    shared = LEARNERS["oracle"](LearnerConfig(critic_hidden=8), info, n_tasks=3, seed=0)
    _, onehot = shared.test_inputs(np.array([1, 3]))
    assert torch.allclose(onehot, torch.tensor([[0.0, 1.0, 0.0], [1 / 3, 1 / 3, 1 / 3]]))

    # one learning step on a batch played only with teammates 0 and 2 of the tiny stream's env
    spec = load_stream(str(tiny / "tiny.yaml"))
    from concordctl.runs.run import env_info, load_team, make_env

    team = load_team(spec)
    env = make_env(spec, team, 4, 0)
    learner = LEARNERS["oracle"](LearnerConfig(critic_hidden=8, oracle_actor="per_teammate", batch_episodes=4,
                                               minibatches=2, actor_minibatches=2, buffer_episodes=8),
                                 env_info(env), n_tasks=2, seed=0)
    learner.before_task(0)
    members = np.array([0, 0, 0, 0])
    before = {t: {k: v.detach().clone() for k, v in learner.actor_params(t).items()} for t in range(2)}
    batch, _ = learner.rollout(env, members, eps=0.3)
    buf = EpisodeBuffer(8, spec.env.horizon, env.record_shape, env.code_dtype, env.n_ai, env.n_teammates)
    buf.add(batch)
    learner.learn(env, batch, buf, eps=0.3)
    assert any(not torch.equal(before[0][k], v) for k, v in learner.actor_params(0).items())
    assert all(torch.equal(before[1][k], v) for k, v in learner.actor_params(1).items())


def test_oracle_critic_per_teammate_values_each_teammates_states_with_its_own_critic():
    """``oracle_critic: per_teammate``: the critic input's one-hot picks the teammate's critic, which
    reads the state alone; a step on one teammate's episodes leaves the other critics untouched."""
    info = {"obs_dim": 7, "state_dim": 7, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    oracle = LEARNERS["oracle"](LearnerConfig(critic_hidden=8, oracle_critic="per_teammate"), info, n_tasks=3, seed=0)
    assert len(oracle.critic.critics) == 3
    state, members = torch.randn(5, 4, 7), np.array([0, 2, 1, 2])
    q, k, b = oracle.critic(oracle.critic_state(state, members))
    assert q.shape == (5, 4, 2, 6) and k.shape == (5, 4, 2) and b.shape == (5, 4)
    for col, m in enumerate(members):
        qm, km, bm = oracle.critic.critics[m](state[:, col])
        assert torch.allclose(q[:, col], qm) and torch.allclose(k[:, col], km) and torch.allclose(b[:, col], bm)
    oracle.before_task(0)
    before = [{k: v.clone() for k, v in c.state_dict().items()} for c in oracle.critic.critics]
    x = oracle.critic_state(state, np.array([1, 1, 1, 1]))
    actions = torch.zeros(5, 4, 2, dtype=torch.long)
    oracle._critic_step(x, actions, torch.ones(5, 4), None)
    moved = [any(not torch.equal(before[i][k], v) for k, v in c.state_dict().items())
             for i, c in enumerate(oracle.critic.critics)]
    assert moved == [False, True, False]
    with pytest.raises(Exception, match="'oracle_critic' must be shared or per_teammate"):
        LearnerConfig.from_overrides({"oracle_critic": "many"}, "test")


def test_oracle_heads_share_a_trunk_and_give_each_teammate_an_output_layer(tiny):
    """``oracle_actor: heads``: one fc1 + GRU trunk, an output layer per teammate; a batch played
    only with teammate 0 moves the trunk and head 0, not head 1."""
    from concordctl.runs.run import env_info, load_team, make_env

    spec = load_stream(str(tiny / "tiny.yaml"))
    env = make_env(spec, load_team(spec), 4, 0)
    learner = LEARNERS["oracle"](LearnerConfig(critic_hidden=8, oracle_actor="heads", batch_episodes=4,
                                               minibatches=2, actor_minibatches=2, buffer_episodes=8),
                                 env_info(env), n_tasks=2, seed=0)
    p0, p1 = learner.actor_params(0), learner.actor_params(1)
    assert p0["fc1.weight"] is p1["fc1.weight"] and not torch.equal(p0["fc2.weight"], p1["fc2.weight"])
    assert set(learner.arrays()) >= {"heads.weight", "heads.bias", "actor.p.fc1__weight"}
    assert not any(k.startswith("actor.p.fc2") for k in learner.arrays())
    learner.before_task(0)
    before = {t: {k: v.detach().clone() for k, v in learner.actor_params(t).items()} for t in range(2)}
    batch, _ = learner.rollout(env, np.zeros(4, dtype=np.int64), eps=0.3)
    buf = EpisodeBuffer(8, spec.env.horizon, env.record_shape, env.code_dtype, env.n_ai, env.n_teammates)
    buf.add(batch)
    learner.learn(env, batch, buf, eps=0.3)
    after0, after1 = learner.actor_params(0), learner.actor_params(1)
    assert not torch.equal(before[0]["fc1.weight"], after0["fc1.weight"])  # the shared trunk learned
    assert not torch.equal(before[0]["fc2.weight"], after0["fc2.weight"])
    assert torch.equal(before[1]["fc2.weight"], after1["fc2.weight"]) and torch.equal(before[1]["fc2.bias"],
                                                                                      after1["fc2.bias"])


@pytest.mark.parametrize("kind, critic, keys", [
    ("per_teammate", "per_teammate", {"actors.0.p.fc1__weight", "actors.1.p.fc2__bias", "critic.critics.1.b.bias"}),
    ("heads", "shared", {"actor.p.fc1__weight", "heads.weight", "critic.b.bias"})])
def test_oracle_variants_train_resume_and_evaluate_from_the_command_line(tiny, tmp_path, kind, critic, keys):
    """An Oracle run with an actor (or a head), and a critic, per teammate saves them all, resumes
    to the same weights and evaluates with the stream's teammates and one outside it."""
    full, part = tmp_path / "full", tmp_path / "part"
    args = ("--stream", str(tiny / "tiny.yaml"), "--algo", "oracle", "--quiet", "--set", f"oracle_actor={kind}",
            "--set", f"oracle_critic={critic}")
    assert _cli("train", *args, "--out", str(full)).exit_code == 0
    w = _weights(full, 2)
    assert keys <= set(w)
    shutil.copytree(full, part)  # as if killed after the first stage
    shutil.rmtree(part / "checkpoints" / "task-02")
    (part / "state.json").write_text(json.dumps({"finished_tasks": 1, "total_tasks": 2, "complete": False}))
    assert _cli("train", *args, "--out", str(part), "--resume").exit_code == 0
    w2 = _weights(part, 2)
    assert all(np.array_equal(w[k], w2[k]) for k in w)
    res = _cli("eval", "matrix", "--run", str(full), "--json", "--extra", "cramped_room/sitter/final")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert len(out["P"]) == 2 and len(out["extra"]["P"]) == 1


def test_uniform_entropy_form_revives_an_action_the_policy_dropped():
    """``entropy_form: uniform``: the bonus is minus the uniform distribution's cross-entropy to the
    unmixed policy; by hand, and its gradient on an action of probability ~0 stays 1/A where the
    entropy's vanishes; masked actions do not count."""
    from concordctl.learners.core import uniform_cross_entropy

    logits = torch.tensor([[5.0, 0.0, 0.0, -30.0, 0.0, 0.0]], requires_grad=True)
    ce = uniform_cross_entropy(logits, None, None)
    want = -torch.log_softmax(logits.detach(), -1).mean()
    assert ce.item() == pytest.approx(want.item())
    ce.backward()
    assert logits.grad[0, 3].item() == pytest.approx(-1 / 6, rel=1e-4)  # descending it raises the dead logit
    dead = logits.detach().clone().requires_grad_(True)
    p = torch.softmax(dead, -1)
    (p * torch.log(p)).sum().backward()
    assert abs(dead.grad[0, 3].item()) < 1e-9
    avail = torch.tensor([[True, True, True, False, True, True]])
    masked = uniform_cross_entropy(logits.detach(), avail, None)
    keep = torch.log_softmax(logits.detach()[avail].view(1, -1), -1)
    assert masked.item() == pytest.approx(-keep.mean().item(), rel=1e-5)
    with pytest.raises(Exception, match="'entropy_form' must be entropy or uniform"):
        LearnerConfig.from_overrides({"entropy_form": "kl"}, "test")


def test_regulariser_estimate_samples_earlier_teammates_without_bias():
    cfg = LearnerConfig(critic_hidden=8, reg_sample=2)
    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    c = Concord(cfg, info, n_tasks=6, seed=0)
    c.before_task(5)
    with torch.no_grad():
        for p in c.hyper.parameters():
            p.add_(0.01 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
        full = cfg.beta_reg * ((c.hyper.flat(c.embeddings[:5]) - c.reg_targets) ** 2).sum()
        estimates = [c.extra_loss(None).item() for _ in range(400)]
    assert np.mean(estimates) == pytest.approx(full.item(), rel=0.1)
    assert np.std(estimates) > 0  # it does sample


@pytest.mark.parametrize("probe", ["actor", "random"])
def test_recognition_probe_random_makes_the_recognisers_episodes_independent_of_the_actor(tiny, probe):
    """``recognition_probe: random``: the episodes stored for the recogniser (and the recognition
    episodes at test) are played with uniformly random actions, so two agents that act differently
    store the same episodes; with the actor probe they do not."""
    from concordctl.runs.run import env_info, load_team, make_env

    spec = load_stream(tiny / "tiny.yaml")
    team = load_team(spec)
    info = env_info(make_env(spec, team, 1, 0))
    cfg = LearnerConfig.from_overrides({**TINY_LEARNER, "recognition_probe": probe}, "test")
    stored = []
    for shift in (0.0, 3.0):
        c = Concord(cfg, info, n_tasks=2, seed=0)
        with torch.no_grad():  # the second agent's generated actor strongly prefers one action
            c.hyper.mlps["fc2"][-1].bias[-6] += shift * 10  # fc2.bias comes last: action 0's logit
        c.before_task(0)
        c.after_task(0, None, lambda n: make_env(spec, team, n, 7))
        stored.append(c.rec_buffer["records.0"].copy())  # the states: where the agent went
        assert c.probe_epsilon(0.05) == (1.0 if probe == "random" else 0.05)
    assert np.array_equal(stored[0], stored[1]) == (probe == "random")
    with pytest.raises(Exception, match="'recognition_probe' must be actor or random"):
        LearnerConfig.from_overrides({"recognition_probe": "mean"}, "test")


def test_recogniser_reset_trains_a_fresh_recogniser_after_every_teammate(tiny):
    """``recogniser_reset``: the recogniser trained after a teammate starts from an initialisation
    drawn from (seed, teammate) alone, whatever it learned before; the default trains the last
    teammate's recogniser further. The reset draws nothing from torch's generator (the run's draws
    after it are those of a run without it), and the training is deterministic."""
    from concordctl.runs.run import env_info, load_team, make_env

    spec = load_stream(tiny / "tiny.yaml")
    team = load_team(spec)
    info = env_info(make_env(spec, team, 1, 0))

    def trained(reset: bool, before: float) -> tuple[dict, torch.Tensor]:
        cfg = LearnerConfig.from_overrides({**TINY_LEARNER, "recogniser_reset": reset, "recogniser_epochs": 1,
                                            "recogniser_patience": 0, "recogniser_lr": 1e-9}, "test")
        c = Concord(cfg, info, n_tasks=2, seed=0)
        with torch.no_grad():  # what the recogniser had learned before this teammate
            for p in c.recogniser.parameters():
                p.fill_(before)
        c.before_task(0)
        c.after_task(0, None, lambda n: make_env(spec, team, n, 7))
        return {k: v.clone() for k, v in c.recogniser.state_dict().items()}, torch.rand(3)

    (a, next_a), (b, next_b) = trained(True, 0.5), trained(True, -0.25)
    assert all(torch.equal(a[k], b[k]) for k in a)  # what it learned before is gone
    assert all(float(a[k].abs().max()) < 0.49 for k in a if k.endswith("weight"))  # a default initialisation
    (c, next_c), (d, _) = trained(False, 0.5), trained(False, -0.25)
    assert not all(torch.equal(c[k], d[k]) for k in c)  # without the reset it trains what it had further
    assert all(float(c[k].abs().max()) > 0.49 for k in c if k.endswith("weight"))
    assert torch.equal(next_a, next_c) and torch.equal(next_a, next_b)  # torch's generator: as without the reset
    again, _ = trained(True, 0.5)
    assert all(torch.equal(a[k], again[k]) for k in a)


@pytest.mark.parametrize("output", ["embedding", "nearest"])
def test_recognition_output_nearest_plays_a_learned_teammates_actor(output):
    """``recognition_output: nearest``: the test actor is generated from the learned embedding
    nearest to the recognised one (only teammates met so far); the default, the paper's, from the
    recognised embedding itself; the recorded predictions stay the recogniser's."""
    from concordctl.learners.core import Probe

    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    c = Concord(LearnerConfig(critic_hidden=8, recognition_output=output), info, n_tasks=3, seed=0)
    c.before_task(1)  # two teammates met: embeddings 0 and 1 (2 is not learned yet)
    z = c.embeddings.detach()
    between = 0.6 * z[0] + 0.4 * z[1]
    preds = torch.stack([between, between, z[2], z[2]])  # 2 players x 2 recognition episodes
    c.recognise = lambda env, records, tm_actions: preds
    policy = c.test_policy(np.array([0, 1]), ["a", "b"], Probe(None, None, None, 2))
    got = [p["fc2.bias"] for p, _, _ in policy.groups]
    if output == "nearest":
        want = [z[0], z[int(torch.cdist(z[2:3], z[:2]).argmin())]]
    else:
        want = [between, z[2]]
    for g, w in zip(got, want):
        assert torch.allclose(g, c.params_for(w)["fc2.bias"])
    assert policy.records["embeddings"]["predicted"][0]["z"] == pytest.approx(between.tolist())
    with pytest.raises(Exception, match="'recognition_output' must be embedding or nearest"):
        LearnerConfig.from_overrides({"recognition_output": "mean"}, "test")

def test_each_recognition_draw_plays_its_own_share_of_the_test_envs():
    """With D draws of R recognition episodes a player, draw d's mean prediction generates the actor
    of the d-th equal share of that player's test envs; the records name each prediction's draw."""
    from concordctl.learners.core import Probe

    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    c = Concord(LearnerConfig(critic_hidden=8), info, n_tasks=2, seed=0)
    preds = torch.randn(2 * 2 * 3, c.cfg.emb_dim, generator=torch.Generator().manual_seed(1))  # 2 players x 2 draws x 3
    c.recognise = lambda env, records, tm_actions: preds
    policy = c.test_policy(np.repeat([0, 1], 4), ["a", "b"], Probe(None, None, None, 3, draws=2))
    assert [(a, b) for _, a, b in policy.groups] == [(0, 2), (2, 4), (4, 6), (6, 8)]
    for g, (p, _, _) in enumerate(policy.groups):  # group g: player g // 2, draw g % 2
        want = c.params_for(preds[3 * g:3 * g + 3].mean(0))
        assert all(torch.allclose(p[k], want[k], atol=1e-6) for k in want)
    rec = policy.records["embeddings"]["predicted"]
    assert [(r["teammate"], r["draw"], r["episode"]) for r in rec] == \
        [(p, d, e) for p in range(2) for d in range(2) for e in range(3)]
    once = c.test_policy(np.repeat([0, 1], 4), ["a", "b"], Probe(None, None, None, 6))  # one draw of all six
    assert [(a, b) for _, a, b in once.groups] == [(0, 4), (4, 8)]


def test_eval_recognises_before_every_test_episode_unless_told_otherwise(tiny, tmp_path):
    run = tmp_path / "c"
    assert _cli("train", "--stream", str(tiny / "tiny.yaml"), "--algo", "concord", "--out", str(run), "--quiet").exit_code == 0
    res = _cli("eval", "matrix", "--run", str(run), "--json", "--episodes", "4")
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["settings"]["recognition_draws"] == 4  # one per test episode
    draws = {(p["teammate"], p["draw"]) for p in json.loads((run / "eval" / "embeddings.json").read_text())["predicted"]}
    assert draws == {(p, d) for p in range(2) for d in range(4)}
    res = _cli("eval", "matrix", "--run", str(run), "--json", "--episodes", "4", "--recognition-draws", "2")
    assert res.exit_code == 0 and json.loads(res.output)["settings"]["recognition_draws"] == 2
    assert len(json.loads((run / "eval" / "embeddings.json").read_text())["predicted"]) == 2 * 2 * 2
    before = (run / "eval" / "matrix.json").read_bytes()
    res = _cli("eval", "matrix", "--run", str(run), "--episodes", "4", "--recognition-draws", "3")
    assert "--recognition-draws must divide the 4 test episodes, got 3; allowed: 1, 2, 4" in str(res.exception)
    assert (run / "eval" / "matrix.json").read_bytes() == before  # refused before any work


def test_buffer_stores_codes_compactly(tiny):
    spec = load_stream(tiny / "tiny.yaml")
    from concordctl.runs.run import load_team, make_env

    env = make_env(spec, load_team(spec), 2, 0)
    buf = EpisodeBuffer(10, 20, env.record_shape, env.code_dtype, 1, 1)
    assert buf.records.dtype == np.int16 and buf.records[0].nbytes == 20 * 2 * 20 * 2  # T x views x cells x 2 bytes


# ------------------------------------------------------------------ end to end
@pytest.mark.parametrize("algo", ALGOS)
def test_every_learner_trains_checkpoints_resumes_and_evaluates(tiny, tmp_path, algo):
    run = tmp_path / algo
    res = _cli("train", "--stream", str(tiny / "tiny.yaml"), "--algo", algo, "--out", str(run), "--quiet")
    assert res.exit_code == 0, res.output
    for t in (1, 2):
        ck = run / "checkpoints" / f"task-{t:02d}"
        assert (ck / "weights.npz").exists() and json.loads((ck / "meta.json").read_text())["task"] == t
        assert (ck / "recogniser.npz").exists() == algo.startswith("concord")
    state = json.loads((run / "state.json").read_text())
    assert {k: state[k] for k in ("finished_tasks", "total_tasks", "complete", "total_steps", "steps_per_teammate")} \
        == {"finished_tasks": 2, "total_tasks": 2, "complete": True, "total_steps": 320, "steps_per_teammate": 160}
    assert state["steps_per_s"] > 0 and state["seconds"]["total"] >= state["seconds"]["rollout"] > 0
    config = json.loads((run / "config.json").read_text())
    assert config["algo"] == algo and config["learner"]["batch_episodes"] == 4
    curves = _curves(run)
    assert [c["stage"] for c in curves] == [1, 1, 2, 2]
    # the policy's entropy, in nats, between a deterministic policy and the uniform one
    assert all(0 < c["entropy"] <= np.log(6) + 1e-6 for c in curves)
    # the size of the actor's signal and of its steps: the actor is non-empty and every iteration moves it
    assert all(c["actor_norm"] > 0 and c["actor_update"] > 0 and c["adv_rms"] >= 0 and c["grad_actor"] >= 0
               for c in curves)

    # an interrupted run (killed after the first teammate) resumes to the same numbers
    cut = tmp_path / f"{algo}-cut"
    shutil.copytree(run, cut)
    shutil.rmtree(cut / "checkpoints" / "task-02")
    (cut / "state.json").write_text(json.dumps({"finished_tasks": 1, "total_tasks": 2, "complete": False}))
    with (cut / "curves.jsonl").open("a") as f:
        f.write('{"stage": 2, "task": 2, "partial": tr')  # a line cut by the kill
    res = _cli("train", "--stream", str(tiny / "tiny.yaml"), "--algo", algo, "--out", str(cut), "--resume", "--quiet")
    assert res.exit_code == 0, res.output
    for ck in ("task-01", "task-02"):  # every checkpoint file the learner's state() wrote, array by array
        files = sorted(p.name for p in (run / "checkpoints" / ck).iterdir())
        assert files == sorted(p.name for p in (cut / "checkpoints" / ck).iterdir())
        for name in (f for f in files if f.endswith(".npz")):
            with np.load(run / "checkpoints" / ck / name) as x, np.load(cut / "checkpoints" / ck / name) as y:
                assert sorted(x.files) == sorted(y.files), name
                assert all(np.array_equal(x[k], y[k]) for k in x.files), (ck, name)
        metas = [json.loads((r / "checkpoints" / ck / "meta.json").read_text()) for r in (run, cut)]
        assert [{k: v for k, v in m.items() if k != "task_seconds"} for m in metas] == \
            [{k: v for k, v in metas[0].items() if k != "task_seconds"}] * 2
    assert _curves(cut) == curves

    # the evaluation matrix
    res = _cli("eval", "matrix", "--run", str(run), "--json")
    assert res.exit_code == 0, res.output
    m = json.loads(res.output)
    assert m["algo"] == algo and m["teammates"] == ["mover", "sitter"] and m["complete"]
    assert len(m["P"]) == 2 and all(len(row) == 2 for row in m["P"])
    for i in range(2):
        for t in range(2):
            assert len(m["episodes"][i][t]) == 2
            assert m["P"][i][t] == pytest.approx(np.mean(m["episodes"][i][t]))
    assert set(m["metrics"]) == {"average", "forgetting", "forward_transfer"}
    assert m["metrics"]["average"] == pytest.approx((m["P"][0][1] + m["P"][1][1]) / 2)
    assert (run / "eval" / "matrix.csv").read_text().startswith("teammate,after_1,after_2")
    assert (run / "eval" / "embeddings.json").exists() == algo.startswith("concord")
    assert m["settings"]["epsilon"] == 0.0  # the stream's eval.epsilon, unset
    res = _cli("eval", "matrix", "--run", str(run), "--json", "--epsilon", "0.5")
    assert res.exit_code == 0 and json.loads(res.output)["settings"]["epsilon"] == 0.5
    assert _cli("eval", "matrix", "--run", str(run), "--epsilon", "2").exit_code == 2


def test_same_seed_same_numbers_and_another_seed_differs(tiny, tmp_path):
    """Determinism: the same seed and configuration give the same weights on the same machine."""
    spec = load_stream(tiny / "tiny.yaml")
    runs = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        d, cfg = prepare_run(spec, "concord", seed, {"rollout_batches": 2, "actor_chunk": 5}, tmp_path / name,
                             False, False)
        train(d, cfg)
        runs.append(_weights(d, 2))
    assert all(np.array_equal(runs[0][k], runs[1][k]) for k in runs[0])
    assert not all(np.array_equal(runs[0][k], runs[2][k]) for k in runs[0])


def test_a_concord_run_is_evaluated_as_concord_id_as_if_trained_so(tiny, tmp_path):
    """``eval matrix --as concord-id`` on a Concord run gives the matrix a Concord (ID) run of the same
    seed gives (its training is Concord's, step for step), in eval/as-concord-id/ beside the run's own
    evaluation, which it leaves as it was; the report reads it as a Concord (ID) run."""
    from concordctl.report import build_report

    runs = {}
    for algo in ("concord", "concord-id"):
        runs[algo] = tmp_path / f"tiny__{algo}__s0"
        res = _cli("train", "--stream", str(tiny / "tiny.yaml"), "--algo", algo, "--out", str(runs[algo]), "--quiet")
        assert res.exit_code == 0, res.output
    for t in (1, 2):
        files = sorted(p.name for p in (runs["concord"] / "checkpoints" / f"task-{t:02d}").glob("*.npz"))
        assert files and files == sorted(p.name for p in (runs["concord-id"] / "checkpoints" / f"task-{t:02d}").glob("*.npz"))
        for name in files:
            with np.load(runs["concord"] / "checkpoints" / f"task-{t:02d}" / name) as x, \
                    np.load(runs["concord-id"] / "checkpoints" / f"task-{t:02d}" / name) as y:
                assert all(np.array_equal(x[k], y[k]) for k in x.files), (t, name)
    concord = runs["concord"]
    assert _cli("eval", "matrix", "--run", str(concord)).exit_code == 0
    own = (concord / "eval" / "matrix.json").read_bytes()
    res = _cli("eval", "matrix", "--run", str(concord), "--as", "concord-id", "--json")
    assert res.exit_code == 0, res.output
    told = json.loads(res.output)
    res = _cli("eval", "matrix", "--run", str(runs["concord-id"]), "--json")
    trained = json.loads(res.output)
    assert told["algo"] == "concord-id" and told["trained_as"] == "concord" and "trained_as" not in trained
    assert told["P"] == trained["P"] and told["episodes"] == trained["episodes"]
    assert json.loads((concord / "eval" / "as-concord-id" / "matrix.json").read_text())["P"] == told["P"]
    assert (concord / "eval" / "as-concord-id" / "matrix.csv").exists()
    assert (concord / "eval" / "matrix.json").read_bytes() == own
    res = _cli("eval", "matrix", "--run", str(concord), "--as", "concord-id")
    assert res.exit_code == 0 and "as-concord-id" in res.output.replace("\n", "") and "as concord-id" in res.output

    rep = build_report([str(concord)], out=tmp_path / "report")
    assert sorted(algo for _, algo in rep.groups) == ["concord", "concord-id"]
    assert rep.groups[("tiny", "concord-id")][0].P.tolist() == told["P"]

    # only a learner trained as the run's: one error naming the run's config.json and the allowed ones, exit 2
    import subprocess
    import sys

    for run, as_algo, allowed in ((concord, "vanilla", "concord, concord-id"), (runs["concord-id"], "concord", "concord-id")):
        p = subprocess.run([sys.executable, "-m", "concordctl.cli.main", "eval", "matrix", "--run", str(run),
                            "--as", as_algo], capture_output=True, text=True)
        err = " ".join(p.stderr.split())
        assert p.returncode == 2 and f"--as {as_algo!r}" in err and str(run / "config.json") in err and allowed in err, err
        assert not (run / "eval" / f"as-{as_algo}").exists()


def test_missing_checkpoint_makes_an_incomplete_matrix(tiny, tmp_path):
    run = tmp_path / "r"
    assert _cli("train", "--stream", str(tiny / "tiny.yaml"), "--algo", "vanilla", "--out", str(run), "--quiet").exit_code == 0
    shutil.rmtree(run / "checkpoints" / "task-01")
    res = _cli("eval", "matrix", "--run", str(run), "--json")
    m = json.loads(res.output)
    assert not m["complete"] and m["missing_checkpoints"] == [1]
    assert m["P"][0][0] is None and m["P"][0][1] is not None
    assert m["metrics"] == {"average": None, "forgetting": None, "forward_transfer": None}
    assert m["checkpoints"] == [1, 2]  # the columns; the missing one is listed apart
    # the report lists the run as incomplete instead of failing or dropping it silently
    res = _cli("report", "--runs", str(run), "--out", str(tmp_path / "rep"), "--json")
    assert res.exit_code == 0, res.output
    assert "incomplete" in (tmp_path / "rep" / "report.md").read_text().lower()


def test_outside_teammates_and_zero_shot(tiny, tmp_path):
    run = tmp_path / "c"
    assert _cli("train", "--stream", str(tiny / "tiny.yaml"), "--algo", "concord", "--out", str(run), "--quiet").exit_code == 0
    with ZooWriter(tiny / "cramped_room.h5") as w:
        w.put(_policy("cramped_room", "other", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    res = _cli("eval", "matrix", "--run", str(run), "--json", "--zero-shot", "--extra", "cramped_room/other/final")
    assert res.exit_code == 0, res.output
    m = json.loads(res.output)
    assert m["settings"]["zero_shot"] and m["extra"]["teammates"] == ["cramped_room/other/final"]
    assert len(m["extra"]["P"][0]) == 2


@pytest.mark.parametrize("args, message", [
    (["--algo", "dqn"], "unknown algorithm 'dqn'"),
    (["--set", "no_such=1"], "unknown learner setting 'no_such'"),
    (["--set", "gamma=lots"], "learner setting 'gamma' must be a number"),
    (["--steps-per-teammate", "0"], "--steps-per-teammate must be positive"),
])
def test_bad_training_input_is_one_clear_error(tiny, tmp_path, args, message):
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "concordctl.cli.main", "train", "--stream", str(tiny / "tiny.yaml"),
                        "--out", str(tmp_path / "x"), "--quiet", *args], capture_output=True, text=True)
    assert p.returncode == 2
    assert message in " ".join(p.stderr.split()), p.stderr
    assert not (tmp_path / "x" / "checkpoints").exists()


def test_existing_run_needs_resume_or_force_and_resume_needs_the_same_config(tiny, tmp_path):
    run = tmp_path / "r"
    base = ["train", "--stream", str(tiny / "tiny.yaml"), "--algo", "vanilla", "--out", str(run), "--quiet"]
    assert _cli(*base).exit_code == 0
    before = (run / "config.json").read_text()
    res = _cli(*base)
    assert res.exit_code != 0 and "--resume" in str(res.exception)
    res = _cli(*base, "--resume", "--set", "lr_actor=1e-3")
    assert res.exit_code != 0 and "different configuration (learner (lr_actor) differ)" in str(res.exception)
    assert (run / "config.json").read_text() == before  # nothing already written is damaged
    # a setting Vanilla does not read (Concord's beta_reg) leaves it the same run
    assert _cli(*base, "--resume", "--set", "beta_reg=1.0").exit_code == 0
    assert _cli(*base, "--force").exit_code == 0


def test_config_differences_count_only_what_the_learner_reads(tiny):
    """Two run records differ for training in the stream (its learner block aside), algo, seed and
    the settings the learner reads; a setting an older record lacks counts as its default."""
    from concordctl.runs.run import config_differences, run_config

    spec = load_stream(str(tiny / "tiny.yaml"))
    new = run_config(spec, "vanilla", 0, {"threads": 1, "entropy_form": "uniform"})
    old = json.loads(json.dumps(new))
    assert config_differences(old, new) == []
    old["learner"]["beta_reg"] = 9.0  # Concord's
    old["learner"].pop("oracle_critic")  # Oracle's, and missing: an older record
    old["stream"]["learner"] = {}  # the resolved settings are what counts
    assert config_differences(old, new) == []
    concord_old, concord_new = {**old, "algo": "concord"}, {**new, "algo": "concord"}
    assert config_differences(concord_old, concord_new) == ["learner (beta_reg)"]
    older = json.loads(json.dumps(new))
    older["learner"].pop("entropy_form")  # missing, so the default (entropy); the new record says uniform
    older["seed"] = 1
    older["stream"]["steps_per_teammate"] = 5
    assert config_differences(older, new) == ["stream", "seed", "learner (entropy_form)"]


def test_a_record_from_before_a_changed_default_keeps_the_behaviour_it_was_trained_with(tiny):
    """CLEAR's clone settings came with defaults other than the behaviour before them
    (``recorded_before``): a config.json that lacks them was trained with the old values, so it
    resumes and rebuilds with those, and counts as differing from a run at today's defaults."""
    from concordctl.learners.registry import RECORDED_BEFORE, record_settings
    from concordctl.runs.run import build_learner, config_differences, run_config

    assert RECORDED_BEFORE == {"clear_clone_scale": "none", "clear_clone_chunk": 0}
    defaults = LearnerConfig()
    assert all(getattr(defaults, k) != v for k, v in RECORDED_BEFORE.items())  # only changed defaults
    spec = load_stream(str(tiny / "tiny.yaml"))
    new = run_config(spec, "clear", 0, {"threads": 1})
    assert (new["learner"]["clear_clone_scale"], new["learner"]["clear_clone_chunk"]) == ("advantage", 50)
    old = json.loads(json.dumps(new))
    for k in RECORDED_BEFORE:
        old["learner"].pop(k)
    assert record_settings(old["learner"])["clear_clone_chunk"] == 0
    assert config_differences(old, new) == ["learner (clear_clone_chunk, clear_clone_scale)"]
    as_then = run_config(spec, "clear", 0, {"threads": 1, "clear_clone_scale": "none", "clear_clone_chunk": 0})
    assert config_differences(old, as_then) == []
    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    rebuilt = build_learner(old, info)
    assert (rebuilt.cfg.clear_clone_scale, rebuilt.cfg.clear_clone_chunk) == ("none", 0)
    assert build_learner(new, info).cfg.clear_clone_scale == "advantage"
    # another learner's record is not touched by CLEAR's: Vanilla reads neither setting
    assert config_differences({**old, "algo": "vanilla"}, {**new, "algo": "vanilla"}) == []


def test_every_registered_learner_is_tested():
    assert sorted(LEARNERS) == sorted(ALGOS)


def test_imported_hsp_actor_is_a_stream_teammate(tmp_path):
    """An HSP CNN actor (20-channel encoding) plays as a stream's teammate in training and evaluation."""
    from concordctl.teammates.policies import HSPCNNPolicy

    torch.manual_seed(0)
    net = HSPCNNPolicy(obs_shape=(5, 4, 20), conv_channels=(4, 4, 4), hidden=8, layer_n=1)
    rec = PolicyRecord(id="cramped_room/hsp-import/final", architecture=net.architecture(), encoding="lossless20",
                       params=to_arrays(net), provenance={"kind": "imported", "layout": "cramped_room",
                                                          "checkpoint": "final"})
    with ZooWriter(tmp_path / "z.h5") as w:
        w.put(rec)
        w.put(_policy("cramped_room", "sitter", [-2.0, -2.0, -2.0, -2.0, 3.0, 1.0]))
    import yaml

    spec = {"name": "imp", "env": {"family": "overcooked", "layout": "cramped_room", "horizon": 20},
            "zoo": str(tmp_path / "z.h5"), "teammates": [rec.id, "cramped_room/sitter/final"],
            "steps_per_teammate": 80, "eval": {"test_episodes": 2, "recognition_episodes": 1}, "learner": TINY_LEARNER}
    (tmp_path / "imp.yaml").write_text(yaml.safe_dump(spec))
    run = tmp_path / "run"
    assert _cli("train", "--stream", str(tmp_path / "imp.yaml"), "--algo", "oracle", "--out", str(run),
                "--quiet").exit_code == 0
    res = _cli("eval", "matrix", "--run", str(run), "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["teammates"] == ["hsp-import", "sitter"]


def test_embedding_init_previous_starts_the_new_actor_near_the_last_one():
    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    for init, near in (("previous", True), ("random", False)):
        c = Concord(LearnerConfig(critic_hidden=8, embedding_init=init, embedding_init_noise=0.1), info, 3, seed=0)
        c.before_task(1)
        gap = (c.embeddings[1] - c.embeddings[0]).norm().item()
        assert (gap < 1.0) == near, (init, gap)
    with pytest.raises(Exception, match="embedding_init"):
        LearnerConfig.from_overrides({"embedding_init": "zeros"}, "test")


def test_lr_embedding_gives_the_embeddings_their_own_rate():
    """``lr_embedding``: the embeddings' Adam group has its own rate (0, the default, is the
    hyper-network's, as in the paper), annealed with the rest; only the embeddings' group moves."""
    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}

    def groups(**kw):
        c = Concord(LearnerConfig(critic_hidden=8, lr_hyper=3e-5, lr_anneal=True, **kw), info, n_tasks=2, seed=0)
        c.before_task(0)
        hyper, emb = c.opt_actor.param_groups
        assert emb["params"] == [c.embeddings] and len(hyper["params"]) == len(list(c.hyper.parameters()))
        return c, hyper, emb

    _, hyper, emb = groups()
    assert hyper["lr"] == emb["lr"] == pytest.approx(3e-5)
    c, hyper, emb = groups(lr_embedding=1e-3)
    assert hyper["lr"] == pytest.approx(3e-5) and emb["lr"] == pytest.approx(1e-3)
    c.anneal(0.25)
    assert hyper["lr"] == pytest.approx(0.75e-5) and emb["lr"] == pytest.approx(2.5e-4)
    with pytest.raises(Exception, match="'lr_embedding' must be 0 .the hyper-network's rate. or positive, got -0.1"):
        LearnerConfig.from_overrides({"lr_embedding": -0.1}, "test")
    assert "lr_embedding" in settings_read_by("concord", {}) and "lr_embedding" not in settings_read_by("vanilla", {})



def test_hyper_step_actor_moves_the_generated_actor_as_a_plain_actors_rmsprop():
    """``hyper_step: actor``: with the hidden layers and embeddings held (rates 0), three steps move
    the current teammate's generated actor exactly as RMSprop moves a plain actor with the same
    loss; the output layers' rate is lr_actor and anneals; the regulariser gets its own Adam even
    with reg_step joint (the step reads the current teammate's gradient alone)."""
    info = {"obs_dim": 10, "state_dim": 10, "n_ai": 1, "n_teammates": 1, "n_actions": 6}
    c = Concord(LearnerConfig(critic_hidden=8, hyper_step="actor", lr_actor=1e-3, lr_anneal=True), info,
                n_tasks=3, seed=0)
    c.before_task(1)
    assert isinstance(c.opt_extra, torch.optim.Adam)
    assert c.opt_actor.param_groups[-1]["lr"] == pytest.approx(1e-3)
    c.anneal(0.5)
    assert [g["lr"] for g in c.opt_actor.param_groups] == pytest.approx([5e-4, 5e-4, 5e-4])
    c.anneal(1.0)
    for g in c.opt_actor.param_groups[:2]:
        g["lr"] = 0.0
    start = {k: v.detach().clone() for k, v in c.actor_params(1).items()}
    other = {k: v.detach().clone() for k, v in c.actor_params(0).items()}
    plain = {k: torch.nn.Parameter(v.clone()) for k, v in start.items()}
    rms = torch.optim.RMSprop(list(plain.values()), lr=1e-3, alpha=0.99, eps=1e-5)
    gen = torch.Generator().manual_seed(3)
    target = {k: torch.randn(v.shape, generator=gen) for k, v in start.items()}
    for _ in range(3):
        c.opt_actor.zero_grad()
        p = c.actor_params(1)
        sum(((p[k] - target[k]) ** 2).sum() for k in p).backward()
        c.opt_actor.step()
        rms.zero_grad()
        sum(((plain[k] - target[k]) ** 2).sum() for k in plain).backward()
        rms.step()
    moved = c.actor_params(1)
    for k in start:
        assert not torch.equal(moved[k].detach(), start[k])
        assert torch.allclose(moved[k].detach(), plain[k].detach(), atol=1e-6), k
    # an earlier teammate's actor moves too (the output layers are shared), by less
    drift = sum(float((c.actor_params(0)[k].detach() - other[k]).norm() ** 2) for k in other)
    step = sum(float((moved[k].detach() - start[k]).norm() ** 2) for k in start)
    assert 0 < drift < step
    with pytest.raises(Exception, match="'hyper_step' must be adam or actor, got 'sgd'"):
        LearnerConfig.from_overrides({"hyper_step": "sgd"}, "test")
    default = Concord(LearnerConfig(critic_hidden=8), info, n_tasks=3, seed=0)
    default.before_task(1)
    assert isinstance(default.opt_actor, torch.optim.Adam) and default.opt_extra is None  # the paper's

# ------------------------------------------------------------------ L2, MAS, A-GEM
def _tiny_learner(tiny, algo: str, **overrides):
    from concordctl.runs.run import env_info, load_team, make_env

    spec = load_stream(tiny / "tiny.yaml")
    team = load_team(spec)
    env = make_env(spec, team, 4, 0)
    learner = LEARNERS[algo](LearnerConfig.from_overrides({**TINY_LEARNER, **overrides}, "test"), env_info(env), 2, 0)
    learner.before_task(0)
    batch, _ = learner.rollout(env, np.zeros(4, dtype=int), eps=0.5)
    buffer = EpisodeBuffer(16, 20, env.record_shape, env.code_dtype, 1, 1)
    buffer.add(batch)
    return learner, env, batch, buffer, lambda n: make_env(spec, team, n, 7)


def _nudge(learner, scale: float = 0.01) -> None:
    with torch.no_grad():
        for p in learner.actor.parameters():
            p.add_(scale * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))


def test_clear_clones_old_actions_and_can_scale_the_clone_by_the_policy_gradient(tiny):
    """CLEAR's clone is the negative log-likelihood of the replayed episodes' actions, times
    ``clear_clone_weight``; with ``clear_clone_scale: advantage`` also times the actor step's
    policy-gradient signal (``StepContext.signal``), so the two are commensurate."""
    outs = {}
    for scale in ("none", "advantage"):
        clear, env, _, buffer, envs = _tiny_learner(tiny, "clear", clear_clone_weight=2.0, clear_clone_scale=scale,
                                                    clear_replay_episodes=4)
        ctx = StepContext(env, 1, list(clear.actor.parameters()), 0.05)
        assert clear.extra_loss(ctx) is None  # nothing replayed at the first teammate
        clear.after_task(0, buffer, envs)
        clear.before_task(1)
        assert clear.replay.episodes == 4
        state = clear.rng.bit_generator.state
        outs[scale] = clear.extra_loss(ctx)
        clear.rng.bit_generator.state = state  # the same replayed episodes, drawn again
        cfg = clear.cfg
        n = max(1, round(cfg.batch_episodes * cfg.clear_replay_fraction / cfg.actor_minibatches))
        idx = clear.rng.integers(clear.replay.episodes, size=n)
        clear.rng.bit_generator.state = state
        nll = -clear.log_likelihood(env, clear.replay.take(idx), clear.actor_params(1))
        assert nll.item() > 0
        want = 2.0 * nll * (0.05 if scale == "advantage" else 1.0)
        assert outs[scale].item() == pytest.approx(want.item(), rel=1e-6)
    assert outs["advantage"].item() == pytest.approx(0.05 * outs["none"].item(), rel=1e-6)
    with pytest.raises(Exception, match="'clear_clone_scale' must be none or advantage, got 'loss'"):
        LearnerConfig.from_overrides({"clear_clone_scale": "loss"}, "test")


def test_log_likelihood_in_pieces_has_the_whole_episodes_value_and_a_truncated_gradient(tiny):
    """``log_likelihood(..., chunk)``: the episodes cut into pieces that start from the GRU state
    reached there give the same value as whole episodes; the gradient is cut at the pieces' starts
    (the recurrent weights' gradient changes, and equals that of a whole-episode pass whose state is
    detached at every piece's start)."""
    clear, env, batch, _, _ = _tiny_learner(tiny, "clear")
    params = {k: v * 30 if k.startswith("fc2") else v for k, v in clear.actor_params(0).items()}  # far from uniform
    T = batch.reward.shape[0]
    assert T == 20
    whole = clear.log_likelihood(env, batch, params)
    same = clear.log_likelihood(env, batch, params, T)  # a piece as long as the episode: whole episodes
    pieces = clear.log_likelihood(env, batch, params, 5)
    assert pieces.item() == pytest.approx(whole.item(), abs=1e-6) and same.item() == whole.item()
    w = params["gru.weight_hh"]
    g_whole, = torch.autograd.grad(whole, w)
    g_pieces, = torch.autograd.grad(pieces, w)
    assert (g_whole - g_pieces).abs().max() > 1e-6  # truncated
    # by hand: a GRU cell step by step, the state detached every 5 steps
    from concordctl.learners.core import masked_mean, mixed_probs
    obs, _ = env.decode(batch.records, np.arange(T)[:, None])
    valid, avail = env.masks(batch.records)
    a = torch.from_numpy(batch.ai_actions)
    x, cols = clear.sequence_inputs(obs, a, batch.members)
    from concordctl.learners.nets import sparse_linear
    y = torch.relu(sparse_linear(x, params["fc1.weight"], params["fc1.bias"], cols))
    h = x.new_zeros(x.shape[1], clear.cfg.actor_hidden)
    logits = []
    for t in range(T):
        if t % 5 == 0:
            h = h.detach()
        h = torch._VF.gru_cell(y[t], h, params["gru.weight_ih"], params["gru.weight_hh"], params["gru.bias_ih"],
                               params["gru.bias_hh"])
        logits.append(torch.nn.functional.linear(h, params["fc2.weight"], params["fc2.bias"]))
    pi = mixed_probs(torch.stack(logits).view(T, a.shape[1], clear.n_ai, -1), 0.0, avail)
    by_hand = masked_mean(torch.log(pi.gather(-1, a.unsqueeze(-1)).squeeze(-1).clamp_min(1e-8)),
                          None if valid is None else valid.unsqueeze(-1))
    g_hand, = torch.autograd.grad(by_hand, w)
    assert by_hand.item() == pytest.approx(pieces.item(), abs=1e-6)
    assert torch.allclose(g_hand, g_pieces, atol=1e-6)


def test_l2_penalises_the_distance_to_the_previous_teammates_weights(tiny):
    l2, env, _, buffer, envs = _tiny_learner(tiny, "l2", l2_lambda=3.0)
    assert l2.extra_loss(None) is None  # nothing to keep at the first teammate
    l2.after_task(0, buffer, envs)
    l2.before_task(1)
    assert l2.extra_loss(None).item() == 0.0
    star = {n: p.detach().clone() for n, p in l2.actor.named_parameters()}
    _nudge(l2)
    want = 1.5 * sum(((p.detach() - star[n]) ** 2).sum() for n, p in l2.actor.named_parameters())
    assert l2.extra_loss(None).item() == pytest.approx(want.item(), rel=1e-5) and want > 0


def test_mas_importance_is_the_output_norms_gradient_and_adds_up_over_teammates(tiny):
    mas, env, _, buffer, envs = _tiny_learner(tiny, "mas", mas_batches=2)
    assert mas.extra_loss(None) is None
    stats = mas.after_task(0, buffer, envs)
    first = {n: o.clone() for n, o in mas.omega.items()}
    assert all((o >= 0).all() for o in first.values()) and stats["mas_importance_mean"] > 0
    # a weight the output does not depend on has no importance: the first layer's inputs that are
    # always zero (most observation features of a 20-step cramped_room episode never light up)
    assert (first["p.fc1__weight"] == 0).any() and (first["p.fc1__weight"] > 0).any()
    mas.before_task(1)
    assert mas.extra_loss(None).item() == 0.0
    _nudge(mas)
    assert mas.extra_loss(None).item() > 0
    mas.after_task(1, buffer, envs)
    assert all((mas.omega[n] >= first[n]).all() for n in first)  # Omega_old + Omega_task
    assert any((mas.omega[n] > first[n]).any() for n in first)


def test_agem_projects_a_gradient_that_would_raise_the_memorys_loss(tiny):
    from concordctl.learners.core import StepContext

    agem, env, batch, buffer, envs = _tiny_learner(tiny, "agem", agem_memory_episodes=1, agem_batch_episodes=1)
    params = list(agem.actor.parameters())
    agem.after_task(0, buffer, envs)
    agem.before_task(1)
    assert agem.memory.episodes == 1
    loss = -agem.log_likelihood(env, agem.memory, agem.actor_params(1))
    g_ref = torch.cat([g.reshape(-1) for g in torch.autograd.grad(loss, params)])
    flat = lambda: torch.cat([p.grad.reshape(-1) for p in params])  # noqa: E731
    noise = torch.randn(g_ref.shape, generator=torch.Generator().manual_seed(1))

    def set_grad(g):
        at = 0
        for p in params:
            p.grad = g[at:at + p.numel()].view_as(p).clone()
            at += p.numel()

    # against the memory: projected onto the plane where the memory's loss does not change
    set_grad(-g_ref + 0.1 * noise)
    agem.before_actor_update(StepContext(env, 1, params))
    g = flat()
    assert torch.dot(g, g_ref).abs() < 1e-4 * g.norm() * g_ref.norm()
    want = -g_ref + 0.1 * noise
    want = want - torch.dot(want, g_ref) / torch.dot(g_ref, g_ref) * g_ref
    assert torch.allclose(g, want, atol=1e-6)
    # along with it: left as it is
    set_grad(g_ref + 0.1 * noise)
    agem.before_actor_update(StepContext(env, 1, params))
    assert torch.equal(flat(), g_ref + 0.1 * noise)
    assert (agem.steps, agem.projected) == (2, 1)
    assert agem.after_task(1, buffer, envs)["agem_projected"] == 0.5
