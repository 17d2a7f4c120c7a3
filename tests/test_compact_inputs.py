"""First layers on compact inputs (only the features a batch uses): the same outputs and the same
parameter gradients as on the full inputs, for every network that reads Overcooked encodings."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from concordctl.compact import compact, nonzero_columns, sparse_linear
from concordctl.learners.nets import DecomposedCritic, Recogniser, TaskCritics, actor_sequence, init_actor_params
from concordctl.teammates.policies import MLPPolicy
from concordctl.zoo.ppo import ValueHead


def _sparse(shape, used: int, seed: int = 0) -> torch.Tensor:
    """Random non-negative inputs whose last axis has only ``used`` features that are ever non-zero."""
    g = torch.Generator().manual_seed(seed)
    D = shape[-1]
    x = torch.zeros(shape)
    cols = torch.randperm(D, generator=g)[:used]
    x[..., cols] = (torch.rand(*shape[:-1], used, generator=g) < 0.3).float() * torch.randint(
        1, 4, (*shape[:-1], used), generator=g).float()
    return x


def _grads(module: torch.nn.Module, loss: torch.Tensor) -> dict[str, torch.Tensor]:
    module.zero_grad()
    loss.backward()
    return {k: p.grad.clone() for k, p in module.named_parameters() if p.grad is not None}


def test_compact_keeps_exactly_the_features_in_use():
    x = _sparse((7, 5, 100), used=20)
    xc, cols = compact(x)
    in_use = torch.nonzero((x != 0).reshape(-1, 100).any(0)).squeeze(1)
    assert torch.equal(cols, in_use) and torch.equal(xc, x[..., in_use])
    x[3, 2, 0] = float("nan")  # a NaN is not a zero: its feature stays, so it reaches the output
    assert 0 in compact(x)[1].tolist()
    dense = torch.rand(4, 100) + 0.1
    assert compact(dense)[1] is None and compact(dense)[0] is dense  # nothing to leave out
    narrow = _sparse((4, 16), used=2)
    assert compact(narrow)[1] is None  # too narrow to bother


def test_sparse_linear_matches_the_full_product_and_its_gradients():
    x = _sparse((50, 300), used=40, seed=1)
    lin = torch.nn.Linear(300, 16)
    full = lin(x)
    g_full = _grads(lin, (full ** 2).sum())
    xc, cols = compact(x)
    part = sparse_linear(xc, lin.weight, lin.bias, cols)
    g_part = _grads(lin, (part ** 2).sum())
    assert torch.allclose(part, full, atol=1e-5)
    for k in g_full:
        assert torch.allclose(g_part[k], g_full[k], atol=1e-4), k
    unused = torch.ones(300, dtype=torch.bool)
    unused[cols] = False
    assert torch.all(g_part["weight"][:, unused] == 0)  # as from the full product: those inputs are 0


def test_the_critic_on_a_compact_state_is_the_critic_on_the_state():
    torch.manual_seed(0)
    critic = DecomposedCritic(260, n_agents=2, n_actions=6, hidden=32)
    with torch.no_grad():  # heads that are not flat, so that every output depends on the trunk
        for head in (critic.value, critic.advantage):
            head.weight.normal_()
    state = _sparse((9, 4, 260), used=60, seed=2)
    q, k, b = critic(state)
    g = _grads(critic, q.square().sum() + k.sum() + b.sum())
    sc, cols = compact(state)
    assert cols is not None
    qc, kc, bc = critic(sc[:, 1:3], cols)  # rows of a compact batch are compact with its columns
    assert torch.allclose(qc, q[:, 1:3], atol=1e-5) and torch.allclose(kc, k[:, 1:3], atol=1e-5)
    qc, kc, bc = critic(sc, cols)
    gc = _grads(critic, qc.square().sum() + kc.sum() + bc.sum())
    assert torch.allclose(bc, b, atol=1e-5)
    for name in g:
        assert torch.allclose(gc[name], g[name], atol=1e-3, rtol=1e-4), name


def test_task_critics_on_a_compact_input_with_a_task_missing_from_the_batch():
    torch.manual_seed(1)
    critics = TaskCritics([DecomposedCritic(200, 1, 6, 16) for _ in range(3)])
    for c in critics.critics:
        with torch.no_grad():
            c.advantage.weight.normal_()
    state = _sparse((6, 5, 200), used=30, seed=3)
    members = torch.tensor([0, 2, 2, 0, 2])  # task 1 is not in the batch: its one-hot column is all 0
    x = torch.cat([state, torch.eye(3)[members].expand(6, 5, 3)], -1)
    xc, cols = compact(x)
    assert cols is not None and 201 not in cols.tolist()
    for a, b in zip(critics(x), critics(xc, cols)):
        assert torch.allclose(a, b, atol=1e-5)


def test_actor_sequence_and_recogniser_on_compact_inputs():
    g = torch.Generator().manual_seed(4)
    p = {k: v.requires_grad_() for k, v in init_actor_params(150, 16, 6, g).items()}
    x = _sparse((12, 3, 150), used=25, seed=5)
    xc, cols = compact(x)
    full = actor_sequence(p, x)
    part = actor_sequence(p, xc, cols=cols)
    assert torch.allclose(part, full, atol=1e-5)
    full.sum().backward()
    want = p["fc1.weight"].grad.clone()
    p["fc1.weight"].grad = None
    part.sum().backward()
    assert torch.allclose(p["fc1.weight"].grad, want, atol=1e-5)
    torch.manual_seed(2)
    rec = Recogniser(150, 16, 4, dropout=0.0)
    assert torch.allclose(rec(xc, cols), rec(x), atol=1e-5)


def test_ppo_actor_and_critic_on_the_features_a_rollout_uses():
    torch.manual_seed(3)
    critic = ValueHead(MLPPolicy((5, 5, 26), (32, 32)))
    flat = _sparse((40, 5 * 5 * 26), used=90, seed=6).to(torch.uint8).numpy()  # flattened lossless obs
    cols = nonzero_columns(flat)
    assert np.array_equal(cols, np.flatnonzero((flat != 0).any(0)))
    x_full = torch.from_numpy(flat.astype(np.float32))
    x_part = torch.from_numpy(flat[:, cols].astype(np.float32))
    logits, v = critic.both(x_full)
    g = _grads(critic, logits.square().sum() + v.sum())
    logits_c, v_c = critic.both(x_part, torch.from_numpy(cols))
    gc = _grads(critic, logits_c.square().sum() + v_c.sum())
    assert torch.allclose(logits_c, logits, atol=1e-5) and torch.allclose(v_c, v, atol=1e-5)
    for name in g:
        assert torch.allclose(gc[name], g[name], atol=1e-4), name
    assert torch.allclose(critic.actor.logits_on(x_part, torch.from_numpy(cols)), critic.actor(x_full), atol=1e-5)


@pytest.mark.parametrize("hidden", [(), (8,)])
def test_mlp_features_on_columns_without_or_with_hidden_layers(hidden):
    torch.manual_seed(5)
    net = MLPPolicy((4, 4, 3), hidden)
    x = _sparse((10, 48), used=7, seed=7)
    cols = torch.nonzero(x.any(0)).squeeze(1)
    assert torch.allclose(net.logits_on(x[:, cols], cols), net(x.reshape(10, 4, 4, 3)), atol=1e-6)
