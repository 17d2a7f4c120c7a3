"""``concordctl zoo import --format hsp-ractor``: HSP actor checkpoints as zoo policies.

The test's network is written here from the published architecture, independently of
``concordctl.teammates.policies``, in HSP's module layout (``R_Actor.base.cnn`` a Sequential,
``R_Actor.act.action_out.linear`` the categorical head) and fed the way HSP feeds it (the env
wrapper multiplies the encoding by 255, the network divides by 255).  What is checked: the imported
policy's action probabilities equal the original's on engine states of an old-format (20-channel)
and a new-format (26-channel) layout; the provenance and stats; files that are not plain state
dicts, wrong keys, wrong shapes and checkpoints of another layout size are refused with one line
naming the file and the key; imported members play with other zoo members; the self-play stats
(mean and standard error) and the source file's name and sha256 in ``zoo list/show --json``; a
partner cloned from a scripted cook scores the same self-play return in our engine as in the
reference package's environment; and a stream of twelve imported partners trains and evaluates.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from collections import deque
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from concordctl.cli.main import main as cli_main
from concordctl.envs.overcooked import OvercookedVecEnv, get_layout
from concordctl.zoo.hsp_import import stderr
from concordctl.teammates.play import Team, play, self_play
from concordctl.teammates.policies import MLPPolicy, to_arrays
from concordctl.teammates.store import PolicyRecord, Zoo, ZooWriter

OLD, NEW = "coordination_ring", "many_orders"  # random1 (onions, 20 channels); many_orders (tomatoes, 26)
CHANNELS = {OLD: 20, NEW: 26}


class HSPActor(nn.Module):
    """HSP's non-recurrent CNN R_Actor, as its state dict is laid out."""

    def __init__(self, W: int, H: int, C: int):
        super().__init__()
        self.base = nn.Module()
        self.base.cnn = nn.Sequential(
            nn.Conv2d(C, 32, 3, 1, 1), nn.ReLU(), nn.Conv2d(32, 64, 3, 1, 1), nn.ReLU(),
            nn.Conv2d(64, 32, 3, 1, 1), nn.ReLU(), nn.Flatten(),
            nn.Linear(32 * W * H, 64), nn.ReLU(), nn.LayerNorm(64),
            nn.Linear(64, 64), nn.ReLU(), nn.LayerNorm(64),
            nn.Linear(64, 64), nn.ReLU(), nn.LayerNorm(64))
        self.act = nn.Module()
        self.act.action_out = nn.Module()
        self.act.action_out.linear = nn.Linear(64, 6)

    def forward(self, wrapped_obs: torch.Tensor) -> torch.Tensor:
        """Logits from HSP's wrapped observation ``encoding * 255``, ``[B, W, H, C]``."""
        x = wrapped_obs.permute(0, 3, 1, 2) / 255.0
        return self.act.action_out.linear(self.base.cnn(x))

    @torch.no_grad()
    def probs(self, encoding: np.ndarray) -> np.ndarray:
        return torch.softmax(self(torch.as_tensor(encoding, dtype=torch.float32) * 255.0), -1).numpy()


def random_actor(layout: str, seed: int) -> HSPActor:
    """Random weights, the layer norms and the head too, so that the probabilities vary a lot."""
    lay = get_layout(layout)
    torch.manual_seed(seed)
    net = HSPActor(lay.width, lay.height, CHANNELS[layout])
    with torch.no_grad():
        for i in (9, 12, 15):
            net.base.cnn[i].weight.normal_(1.0, 0.5)
            net.base.cnn[i].bias.normal_(0.0, 0.5)
        net.act.action_out.linear.weight.mul_(8.0)
    return net.eval()


def random_play_states(layout: str, n: int = 64, seed: int = 0) -> np.ndarray:
    """``n`` observations ``[n, W, H, C]`` (both chefs' views) of states reached by random play."""
    enc = "lossless20" if CHANNELS[layout] == 20 else "lossless"
    env = OvercookedVecEnv(layout, num_envs=n // 2, horizon=400, seed=seed, obs=None, auto_reset=False)
    rng = np.random.default_rng(seed)
    for _ in range(int(rng.integers(60, 120))):
        env.step(rng.choice(6, size=(n // 2, 2), p=[0.15, 0.15, 0.15, 0.15, 0.1, 0.3]))
    obs = env.encode(enc)
    return obs.reshape(n, *obs.shape[2:]).astype(np.float32)


def concordctl(capsys, *args: str) -> tuple[int, str, str]:
    """Run the ``concordctl`` entry point in-process (exit code, stdout, stderr)."""
    old = sys.argv
    sys.argv = ["concordctl", *map(str, args)]
    try:
        cli_main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        sys.argv = old
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_error(code: int, err: str, *needles: str) -> str:
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    d = tmp_path_factory.mktemp("hsp")
    nets, files = {}, {}
    for k, layout in enumerate((OLD, NEW)):
        nets[layout] = random_actor(layout, seed=10 + k)
        files[layout] = d / f"{layout}_actor.pt"
        torch.save(nets[layout].state_dict(), files[layout])  # the way HSP saves its actors
    return nets, files


# --------------------------------------------------------------------------------------------
# the core: import, then the same action probabilities
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("layout", [OLD, NEW])
def test_imported_policy_has_the_original_action_probabilities(checkpoints, tmp_path, capsys, layout):
    nets, files = checkpoints
    zoo = tmp_path / "zoo.h5"
    code, out, err = concordctl(capsys, "zoo", "import", "--format", "hsp-ractor", "--layout", layout,
                                "--name", "paper", "--episodes", "4", "--zoo", zoo, files[layout])
    assert code == 0, err
    entry = f"{layout}/paper-0/final"
    assert entry in out
    with Zoo(zoo) as z:
        assert z.ids() == [entry]
        rec = z.policy(entry)
    W, H = get_layout(layout).width, get_layout(layout).height
    assert rec.encoding == ("lossless20" if layout == OLD else "lossless")
    assert rec.architecture == {"class": "hsp-cnn", "obs_shape": [W, H, CHANNELS[layout]],
                                "conv_channels": [32, 64, 32], "hidden": 64, "layer_n": 2, "n_actions": 6}
    assert sorted(rec.params) == sorted(nets[layout].state_dict())  # HSP's names, copied as they are
    assert rec.provenance["kind"] == "imported" and rec.provenance["format"] == "hsp-ractor"
    assert rec.provenance["layout"] == layout and rec.provenance["checkpoint"] == "final"
    assert rec.provenance["source_file"] == files[layout].name
    assert rec.provenance["source_sha256"] == hashlib.sha256(files[layout].read_bytes()).hexdigest()
    assert rec.stats["sparse_return"]["episodes"] == 4 and "action_distribution" in rec.stats

    obs = random_play_states(layout, 64)
    assert obs.shape == (64, W, H, CHANNELS[layout])
    want = nets[layout].probs(obs)
    with torch.no_grad():
        got = torch.softmax(rec.network()(torch.from_numpy(obs)), -1).numpy()
    assert want.std(0).max() > 0.05  # the states and weights tell the actions apart
    diff = float(np.abs(got - want).max())
    print(f"{layout}: max |p_zoo - p_hsp| over {len(obs)} states = {diff:.3g}")
    assert diff < 1e-6
    # greedy play in the engine through Team takes the original network's argmax
    team = Team.from_records([rec])
    seat_obs = obs.reshape(32, 2, *obs.shape[1:])
    actions = team.act(lambda kind: seat_obs, 1, np.zeros(32, dtype=int), torch.Generator(), greedy=True)
    np.testing.assert_array_equal(actions, want.reshape(32, 2, 6)[:, 1].argmax(-1))


def _zoo_with_an_mlp_member(tmp_path):
    """A zoo holding one self-play MLP member on the old-dynamics layout (seeded weights)."""
    zoo = tmp_path / "zoo.h5"
    torch.manual_seed(0)
    mlp = MLPPolicy((5, 5, 26), (16,))
    with ZooWriter(zoo) as w:
        w.put(PolicyRecord(f"{OLD}/sp-0/final", mlp.architecture(), "lossless", to_arrays(mlp),
                           {"kind": "sp", "layout": OLD, "checkpoint": "final"}))
    return zoo


def test_self_play_stats_have_a_standard_error_and_json_carries_the_source(checkpoints, tmp_path, capsys):
    """The default is 32 self-play episodes; the table prints the mean with its standard error; ``zoo
    list --json`` and ``zoo show --json`` name the source file and its sha256 (imported entries only)."""
    nets, files = checkpoints
    zoo = _zoo_with_an_mlp_member(tmp_path)
    code, out, err = concordctl(capsys, "zoo", "import", "--format", "hsp-ractor", "--layout", OLD, "--seed", "5",
                                "--zoo", zoo, files[OLD])
    assert code == 0, err
    entry = f"{OLD}/{OLD}_actor/final"
    with Zoo(zoo) as z:
        rec = z.policy(entry)
    sp = rec.stats["sparse_return"]
    assert sp["episodes"] == 32 and rec.provenance["stats_seed"] == 5
    again = self_play(OLD, Team.from_records([rec]), 0, episodes=32, seed=5).sparse_return  # the same games
    assert sp["mean"] == pytest.approx(again.mean())
    assert sp["stderr"] == pytest.approx(again.std(ddof=1) / np.sqrt(32))  # 0 for a random network: see below
    assert f"{sp['mean']:.1f} ± {sp['stderr']:.1f}" in out and "sqrt(32)" in out
    assert stderr(np.array([1.0, 2.0, 3.0, 4.0])) == pytest.approx(np.sqrt(5 / 3) / 2) and stderr(np.ones(1)) is None
    digest = hashlib.sha256(files[OLD].read_bytes()).hexdigest()
    code, out, err = concordctl(capsys, "zoo", "list", "--zoo", zoo, "--json")
    rows = {r["id"]: r for r in json.loads(out)}
    assert rows[entry]["source_file"] == files[OLD].name and rows[entry]["source_sha256"] == digest
    assert rows[entry]["self_play_return_stderr"] == pytest.approx(sp["stderr"])
    assert "source_sha256" not in rows[f"{OLD}/sp-0/final"]  # trained here: no source file
    code, out, err = concordctl(capsys, "zoo", "show", entry, "--zoo", zoo, "--json")
    doc = json.loads(out)
    assert doc["source_file"] == files[OLD].name and doc["source_sha256"] == digest
    assert doc["stats"]["sparse_return"]["stderr"] == pytest.approx(sp["stderr"])
    code, out, err = concordctl(capsys, "zoo", "show", f"{OLD}/sp-0/final", "--zoo", zoo, "--json")
    assert "source_sha256" not in json.loads(out)


def test_ids_from_file_stems_and_reimport(checkpoints, tmp_path, capsys):
    nets, files = checkpoints
    zoo = tmp_path / "zoo.h5"
    args = ["zoo", "import", "--format", "hsp-ractor", "--layout", "random1", "--episodes", "2", "--zoo", zoo]
    code, out, err = concordctl(capsys, *args, files[OLD])
    assert code == 0, err
    entry = f"{OLD}/{OLD}_actor/final"  # the alias random1 resolves to the canonical name
    with Zoo(zoo) as z:
        assert z.ids() == [entry]
    code, out, err = concordctl(capsys, *args, files[OLD])  # the same file again: kept
    assert code == 0 and "kept" in out, err
    other = tmp_path / files[OLD].name
    torch.save(random_actor(OLD, seed=99).state_dict(), other)
    code, _, err = concordctl(capsys, *args, other)  # same stem, other weights: refused without --force
    one_line_error(code, err, entry, "--force")
    code, _, err = concordctl(capsys, *args, "--force", other)
    assert code == 0, err
    with Zoo(zoo) as z:
        assert z.policy(entry).provenance["source_sha256"] == hashlib.sha256(other.read_bytes()).hexdigest()
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / files[OLD].name).write_bytes(files[OLD].read_bytes())
    code, _, err = concordctl(capsys, *args, files[OLD], sub / files[OLD].name)  # two files, one stem
    one_line_error(code, err, "--name")


# --------------------------------------------------------------------------------------------
# refusals: one red line naming the file and the field; the zoo is not touched
# --------------------------------------------------------------------------------------------

def _import(capsys, zoo, layout, path):
    return concordctl(capsys, "zoo", "import", "--format", "hsp-ractor", "--layout", layout, "--episodes", "1",
                      "--zoo", zoo, path)


def test_refuses_files_that_are_not_plain_state_dicts(checkpoints, tmp_path, capsys):
    nets, _ = checkpoints
    zoo = tmp_path / "zoo.h5"
    module = tmp_path / "module.pt"
    torch.save(nets[OLD], module)  # a pickled nn.Module: weights_only loading refuses to unpickle it
    line = one_line_error(*_import(capsys, zoo, OLD, module)[::2], str(module), "not a plain PyTorch state dict")
    assert "weights_only" in line
    wrapped = tmp_path / "wrapped.pt"
    torch.save({"model": nets[OLD].state_dict(), "step": 3}, wrapped)  # loads, but is not a state dict
    one_line_error(*_import(capsys, zoo, OLD, wrapped)[::2], str(wrapped), "'model'", "not a tensor")
    text = tmp_path / "notes.pt"
    text.write_text("not a checkpoint")
    one_line_error(*_import(capsys, zoo, OLD, text)[::2], str(text), "not a plain PyTorch state dict")
    one_line_error(*_import(capsys, zoo, OLD, tmp_path / "missing.pt")[::2], "missing.pt", "not found")
    assert not zoo.exists()


def test_refuses_wrong_keys_and_shapes_naming_the_first_mismatch(checkpoints, tmp_path, capsys):
    nets, _ = checkpoints
    zoo = tmp_path / "zoo.h5"
    sd = nets[OLD].state_dict()

    def saved(name, d):
        p = tmp_path / name
        torch.save(d, p)
        return p

    renamed = saved("renamed.pt", {("base.cnn.8.weight" if k == "base.cnn.7.weight" else k): v for k, v in sd.items()})
    one_line_error(*_import(capsys, zoo, OLD, renamed)[::2], str(renamed), "'base.cnn.7.weight'", "missing")
    extra = saved("extra.pt", {**sd, "base.rnn.rnn.weight_ih_l0": torch.zeros(3)})
    one_line_error(*_import(capsys, zoo, OLD, extra)[::2], "'base.rnn.rnn.weight_ih_l0'", "unexpected")
    nested = saved("nested.pt", {k.replace("base.cnn.", "base.cnn.cnn."): v for k, v in sd.items()})
    one_line_error(*_import(capsys, zoo, OLD, nested)[::2], "'base.cnn.0.weight'", "missing", "base.cnn.cnn.0.weight")
    head = saved("head.pt", {**sd, "act.action_out.linear.weight": torch.zeros(5, 64)})
    one_line_error(*_import(capsys, zoo, OLD, head)[::2], str(head), "'act.action_out.linear.weight'",
                   "[5, 64]", "[6, 64]")
    ints = saved("ints.pt", {**sd, "base.cnn.9.bias": torch.zeros(64, dtype=torch.int64)})
    one_line_error(*_import(capsys, zoo, OLD, ints)[::2], "'base.cnn.9.bias'", "floating point")
    assert not zoo.exists()


def test_refuses_a_checkpoint_for_another_layout(checkpoints, tmp_path, capsys):
    _, files = checkpoints
    zoo = tmp_path / "zoo.h5"
    # a 5 x 5 network on the 9 x 6 asymmetric_advantages_s8: the first linear layer's width differs
    line = one_line_error(*_import(capsys, zoo, "unident_s8", files[OLD])[::2], str(files[OLD]),
                          "'base.cnn.7.weight'", "[64, 800]", "[64, 1728]")
    assert "another size" in line
    # a 26-channel network on an onion-only layout of the same size: the first convolution's input
    one_line_error(*_import(capsys, zoo, OLD, files[NEW])[::2], "'base.cnn.0.weight'", "26", "20", "--encoding")
    assert not zoo.exists()


def test_one_real_process_refusal_and_format_check(checkpoints, tmp_path):
    _, files = checkpoints
    r = subprocess.run([sys.executable, "-m", "concordctl.cli.main", "zoo", "import", "--format", "zsc-eval",
                        "--layout", OLD, "--zoo", str(tmp_path / "z.h5"), str(files[OLD])],
                       capture_output=True, text=True, timeout=120)
    one_line_error(r.returncode, r.stderr, "--format", "hsp-ractor")


# --------------------------------------------------------------------------------------------
# imported members play with the others
# --------------------------------------------------------------------------------------------

def test_imported_member_crossplays_with_an_mlp_member(checkpoints, tmp_path, capsys):
    nets, files = checkpoints
    zoo = _zoo_with_an_mlp_member(tmp_path)
    code, _, err = _import(capsys, zoo, OLD, files[OLD])
    assert code == 0, err
    with Zoo(zoo) as z:
        records = [z.policy(i) for i in z.ids()]
    assert [r.encoding for r in records] == ["lossless20", "lossless"]
    team = Team.from_records(records)
    result = play(OLD, team, np.array([0, 0, 1, 1]), team, np.array([0, 1, 0, 1]), horizon=50, seed=1)
    again = play(OLD, team, np.array([0, 0, 1, 1]), team, np.array([0, 1, 0, 1]), horizon=50, seed=1)
    np.testing.assert_array_equal(result.action_counts, again.action_counts)
    assert result.action_counts.sum() == 4 * 2 * 50
    code, out, err = concordctl(capsys, "zoo", "list", "--zoo", zoo, "--json")
    rows = {r["id"]: r for r in json.loads(out)}
    assert rows[f"{OLD}/{OLD}_actor/final"]["architecture"] == "hsp-cnn"
    assert rows[f"{OLD}/{OLD}_actor/final"]["kind"] == "imported"


# --------------------------------------------------------------------------------------------
# self-play return: our engine vs the partner's own environment (the reference package)
# --------------------------------------------------------------------------------------------

DIRS = ((0, -1), (0, 1), (1, 0), (-1, 0))  # north, south, east, west: action indices 0-3


class ScriptedCook:
    """A hand-written onion-soup cook on state dicts: fetch onions for pots that need them, a dish
    when a soup cooks, the soup, serve; shortest paths around the other chef."""

    def __init__(self, layout: str, rng: np.random.Generator):
        lay = get_layout(layout)
        self.rng = rng
        self.tiles = {(x, y): c for y, row in enumerate(lay.terrain) for x, c in enumerate(row)}
        self.floor = {p for p, c in self.tiles.items() if c == " "}

    def of(self, kind: str) -> list:
        return [p for p, c in self.tiles.items() if c == kind]

    def act(self, st: dict, me: int) -> int:
        players = st["players"]
        pos, ori = tuple(players[me]["position"]), tuple(players[me]["orientation"])
        other = tuple(players[1 - me]["position"])
        held = [(p["held_object"] or {}).get("name") for p in players]
        objs = {tuple(o["position"]): o for o in st["objects"]}
        pots = self.of("P")
        busy = [p for p in pots if p in objs and (objs[p]["is_cooking"] or objs[p]["is_ready"])]
        fillable = [p for p in pots if p not in busy and len(objs.get(p, {"_ingredients": []})["_ingredients"]) < 3]
        if held[me] == "onion":
            targets = fillable or [p for p in self.of("X") if p not in objs]
        elif held[me] == "dish":
            targets = [p for p in busy if objs[p]["is_ready"]] or busy or pots
        elif held[me] == "soup":
            targets = self.of("S")
        else:
            need = sum(3 - len(objs.get(p, {"_ingredients": []})["_ingredients"]) for p in fillable)
            dish_time = busy or need <= sum(h == "onion" for h in held)
            targets = self.of("D") if dish_time and not any(h in ("dish", "soup") for h in held) else self.of("O")
        goals: dict = {}
        for t in targets:
            for k, (dx, dy) in enumerate(DIRS):
                if (t[0] - dx, t[1] - dy) in self.floor:
                    goals.setdefault((t[0] - dx, t[1] - dy), k)
        if pos in goals:
            return 5 if DIRS[goals[pos]] == ori else goals[pos]  # face the target, then interact
        prev, queue = {pos: None}, deque([pos])
        while queue:
            c = queue.popleft()
            if c in goals:
                while prev[c][0] != pos:
                    c = prev[c][0]
                return prev[c][1]
            for k, (dx, dy) in enumerate(DIRS):
                n = (c[0] + dx, c[1] + dy)
                if n in self.floor and n not in prev and n != other:
                    prev[n] = (c, k)
                    queue.append(n)
        return int(self.rng.integers(4))  # boxed in by the other chef: a random step breaks the standoff


def clone_scripted_cook(layout: str, seed: int = 0, envs: int = 16, epochs: int = 8) -> tuple[HSPActor, float]:
    """An HSP-architecture actor behaviour-cloned from the scripted cook (its own play, 10% random
    actions for coverage); returns it and the cook's mean return."""
    enc = "lossless20" if CHANNELS[layout] == 20 else "lossless"
    rng = np.random.default_rng(seed)
    env = OvercookedVecEnv(layout, num_envs=envs, horizon=400, seed=seed, obs=None, auto_reset=False)
    cook = ScriptedCook(layout, rng)
    xs, ys = [], []
    for _ in range(400):
        acts = np.array([[cook.act(s, 0), cook.act(s, 1)] for s in env.get_state_dicts()])
        xs.append(env.encode(enc))
        ys.append(acts.copy())
        noise = rng.random(acts.shape) < 0.1
        acts[noise] = rng.integers(6, size=int(noise.sum()))
        _, _, _, info = env.step(acts)
    cook_return = float(info["episode"]["sparse_return"].mean())
    x = torch.from_numpy(np.concatenate(xs).reshape(-1, *xs[0].shape[2:]).astype(np.float32)) * 255.0
    y = torch.from_numpy(np.concatenate(ys).reshape(-1))
    lay = get_layout(layout)
    torch.manual_seed(seed)
    net = HSPActor(lay.width, lay.height, CHANNELS[layout])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=gen)
        for i in range(0, len(x), 256):
            idx = perm[i:i + 256]
            loss = nn.functional.cross_entropy(net(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    return net.eval(), cook_return


def reference_self_play(layout: str, net: HSPActor, episodes: int, seed: int) -> np.ndarray:
    """Sparse returns of ``net`` with itself in the reference package's environment (sampled
    actions, 400 steps).  The 26-channel observation is the reference's own
    ``lossless_state_encoding``; HSP's 20-channel one is our engine's, of the reference's state."""
    from concordctl.envs.overcooked import reference as ref

    mdp = ref.reference_mdp(layout)
    states = [mdp.get_standard_start_state() for _ in range(episodes)]
    old = CHANNELS[layout] == 20
    encoder = OvercookedVecEnv(layout, num_envs=episodes, obs=None, auto_reset=False) if old else None
    rng = np.random.default_rng(seed)
    returns = np.zeros(episodes)
    for _ in range(400):
        if old:
            encoder.set_state_dicts([s.to_dict() for s in states])
            obs = encoder.encode("lossless20")
        else:
            obs = np.stack([np.stack(mdp.lossless_state_encoding(s, horizon=400)) for s in states])
        p = net.probs(obs.reshape(-1, *obs.shape[2:]).astype(np.float32)).astype(np.float64)
        acts = np.array([rng.choice(6, p=q / q.sum()) for q in p]).reshape(episodes, 2)
        for e in range(episodes):
            states[e], infos = mdp.get_state_transition(states[e], ref.actions(acts[e]))
            returns[e] += sum(infos["sparse_reward_by_agent"])
    return returns


@pytest.mark.parametrize("layout", [OLD, pytest.param(NEW, marks=pytest.mark.slow)])  # about 15 s each
def test_self_play_return_matches_the_reference_environment(tmp_path, capsys, layout):
    pytest.importorskip("overcooked")
    net, cook_return = clone_scripted_cook(layout)
    ckpt = tmp_path / "actor.pt"
    torch.save(net.state_dict(), ckpt)
    zoo = tmp_path / "zoo.h5"
    n = 48
    code, out, err = concordctl(capsys, "zoo", "import", "--format", "hsp-ractor", "--layout", layout, "--episodes",
                                n, "--seed", 7, "--zoo", zoo, ckpt)
    assert code == 0, err
    with Zoo(zoo) as z:
        rec = z.policy(f"{layout}/actor/final")
    ours = self_play(layout, Team.from_records([rec]), 0, episodes=n, seed=7).sparse_return
    # the import measured the same games: its mean and standard error, printed side by side
    sp = rec.stats["sparse_return"]
    assert sp["episodes"] == n and sp["mean"] == pytest.approx(ours.mean())
    assert sp["stderr"] == pytest.approx(ours.std(ddof=1) / np.sqrt(n)) and sp["stderr"] > 0
    assert f"{sp['mean']:.1f} ± {sp['stderr']:.1f}" in out
    theirs = reference_self_play(layout, net, n, seed=8)
    se = float(np.sqrt(ours.var(ddof=1) / n + theirs.var(ddof=1) / n))
    print(f"{layout}: scripted cook {cook_return:.1f}; cloned actor self-play, {n} episodes each: ours "
          f"{ours.mean():.1f} ± {ours.std(ddof=1) / np.sqrt(n):.1f}, reference {theirs.mean():.1f} ± "
          f"{theirs.std(ddof=1) / np.sqrt(n):.1f} (s.e.); difference {ours.mean() - theirs.mean():+.1f}, s.e. {se:.1f}")
    assert theirs.mean() > 60  # it cooks: several soups an episode, so the comparison means something
    # the two means are estimates of one expected return: their difference is within 4 standard errors
    assert abs(ours.mean() - theirs.mean()) < 4 * se


# --------------------------------------------------------------------------------------------
# a stream of imported partners, end to end: import, train, evaluation matrix
# --------------------------------------------------------------------------------------------

def test_a_stream_of_twelve_imported_partners_trains_and_evaluates(tmp_path, capsys):
    """docs/streams.md's stream of twelve imported HSP partners of one layout (here fake checkpoints
    with random weights, one ``actor.pt`` per run folder as HSP writes them), at a tiny budget."""
    import yaml

    files = []
    for k in range(12):
        (tmp_path / "partners" / f"run{k}").mkdir(parents=True)
        files.append(tmp_path / "partners" / f"run{k}" / "actor.pt")
        torch.save(random_actor(OLD, seed=100 + k).state_dict(), files[-1])
    zoo = tmp_path / "zoo" / "coordination_ring_hsp.h5"
    code, out, err = concordctl(capsys, "zoo", "import", "--format", "hsp-ractor", "--layout", "random1", "--name",
                                "hsp", "--episodes", "1", "--zoo", zoo, *files)
    assert code == 0, err
    # the spec docs/streams.md shows, at a tiny budget
    doc = (Path(__file__).resolve().parents[1] / "docs" / "streams.md").read_text()
    spec = yaml.safe_load(doc.split("# coord_ring_hsp.yaml:")[1].split("```")[0].split("\n", 1)[1])
    assert spec["teammates"] == [{"select": {"kind": "imported", "checkpoint": "final",
                                             "match": "coordination_ring/hsp-*/final", "count": 12}}]
    spec.update(zoo=str(zoo), steps_per_teammate=20, eval={"test_episodes": 1, "recognition_episodes": 1},
                learner={"batch_episodes": 2, "minibatches": 1, "recogniser_train_episodes": 2,
                         "recogniser_val_episodes": 1, "recogniser_epochs": 2, "critic_hidden": 16,
                         "buffer_episodes": 8, "threads": 1, "rollout_batches": 1})
    spec["env"]["horizon"] = 10
    (tmp_path / "coord_ring_hsp.yaml").write_text(yaml.safe_dump(spec))
    run = tmp_path / "run"
    code, out, err = concordctl(capsys, "train", "--stream", tmp_path / "coord_ring_hsp.yaml", "--algo", "concord",
                                "--out", run, "--quiet")
    assert code == 0, err
    config = json.loads((run / "config.json").read_text())
    ids = [f"{OLD}/hsp-{n}/final" for n in sorted(range(12), key=str)]  # zoo order: hsp-0, hsp-1, hsp-10, ...
    assert [t["ids"][0] for t in config["stream"]["tasks"]] == ids
    code, out, err = concordctl(capsys, "eval", "matrix", "--run", run, "--json")
    assert code == 0, err
    m = json.loads(out)
    assert m["teammate_ids"] == ids and m["teammates"] == [i.split("/")[1] for i in ids]
    assert m["complete"] and len(m["P"]) == 12 and all(len(row) == 12 for row in m["P"])
    assert all(v is not None for row in m["P"] for v in row)
    assert m["P"] == json.loads((run / "eval" / "matrix.json").read_text())["P"]
    with Zoo(zoo) as z:
        assert {z.summary(i)["encoding"] for i in ids} == {"lossless20"}  # HSP's exact 20-channel view
