"""The HDF5 zoo (``concordctl.teammates.store``), its architectures (``concordctl.teammates.policies``) and
batched play of zoo members (``concordctl.teammates.play``).

What is checked: every policy kind with both registered architectures survives a file unchanged
(records, arrays, network outputs); trajectory sets with numbers and text survive; the layout of
the file and its sha256 follow ``docs/zoo-format.md`` (recomputed here from the raw HDF5 contents,
not with the store's own code); damaged, foreign, newer and tampered files are refused with a
``ZooError`` naming the file; writing is all or nothing, under a lock, also when the writing
process is killed; ``Team`` and ``play`` pair members as asked and are deterministic for a seed.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from concordctl.envs.overcooked.engine import ACTION_NAMES, EVENT_NAMES, HSP_EVENT_NAMES
from concordctl.errors import ConcordError
from concordctl.teammates import policies
from concordctl.teammates.scripted import ScriptedPolicy
from concordctl.teammates.play import PlayResult, Team, play
from concordctl.teammates.policies import MLPPolicy, UniformPolicy, build, load_arrays, to_arrays
from concordctl.teammates.store import (
    ENCODINGS,
    FORMAT,
    KINDS,
    SCHEMA_VERSION,
    PolicyRecord,
    TrajectorySet,
    Zoo,
    ZooError,
    ZooWriter,
    check_id,
)

LAYOUT = "coordination_ring"  # 5 x 5, onions only: both encodings apply
OBS_SHAPE = {"lossless": (5, 5, 26), "lossless20": (5, 5, 20)}
ARCHS = ("mlp", "uniform", "categorical")
CHECKPOINT_OF = {"sp": "final", "mep": "mid", "hsp": "init", "bc": "final", "scripted": None, "imported": "final",
                 "dop": "expert"}


# --------------------------------------------------------------------------------------------
# building blocks
# --------------------------------------------------------------------------------------------

def provenance(kind: str, seed: int = 0) -> dict:
    """A provenance record of the kind the zoo builders write (FACTS 2 for the checkpoints)."""
    prov = {"kind": kind, "layout": LAYOUT}
    if CHECKPOINT_OF[kind] is not None:
        prov["checkpoint"] = CHECKPOINT_OF[kind]
    if kind in ("sp", "mep", "hsp", "bc"):
        prov["seed"] = seed
        prov["training_steps"] = {"init": 0, "mid": 150_000, "final": 300_000}[CHECKPOINT_OF[kind]]
    if kind == "mep":
        prov.update(population_size=8, member=3, alpha=0.01)
    if kind == "hsp":
        prov["hidden_reward_weights"] = {"pickup_onion_from_O": 10, "pickup_dish_from_D": 0, "SOUP_PICKUP": -10,
                                         "PLACEMENT_IN_POT": 10, "delivery": 0, "sparse": 1}
    if kind == "bc":
        prov["data"] = {"source": "overcooked-ai 1.1.0 clean_train_trials", "split": "train", "workers": [3, 7],
                        "samples": 1234, "seats": "both"}
    if kind == "imported":
        prov.update(source="ZSC-Eval checkpoint", note="ünïcode survives, so do \"quotes\" and \\ backslashes")
    return prov


def policy_id(kind: str, arch: str) -> str:
    return f"{LAYOUT}/{kind}-{arch}/{CHECKPOINT_OF[kind] or 'scripted'}"


def make_net(arch: str, encoding: str, seed: int) -> policies.PolicyNet:
    torch.manual_seed(seed)
    if arch == "uniform":
        return UniformPolicy()
    if arch == "categorical":
        return policies.CategoricalPolicy(logits=torch.randn(6))
    return MLPPolicy(OBS_SHAPE[encoding], hidden=(16, 8), activation="relu" if seed % 2 else "tanh")


def record_of(net: policies.PolicyNet, entry_id: str, encoding: str, prov: dict, stats: dict | None = None):
    return PolicyRecord(entry_id, net.architecture(), encoding, to_arrays(net), prov, dict(stats or {}))


def uniform_record(entry_id: str = f"{LAYOUT}/scripted-extra", **prov) -> PolicyRecord:
    return record_of(UniformPolicy(), entry_id, "lossless", {"kind": "scripted", "layout": LAYOUT, **prov})


def play_stats(horizon: int = 30) -> dict:
    team = Team([UniformPolicy()], ["lossless"])
    return play(LAYOUT, team, np.zeros(3, int), team, np.zeros(3, int), horizon=horizon, seed=0).stats()


def trajectory_sets() -> dict[str, TrajectorySet]:
    rng = np.random.default_rng(0)
    n = 40
    states = [json.dumps({"players": [{"position": [int(rng.integers(5)), 1], "held_object": None}],
                          "timestep": t, "note": "café ☕ 𝄞"}) for t in range(n)]
    human = TrajectorySet(f"human/{LAYOUT}/train", {
        "states": np.array(states, dtype=object),            # JSON text, > 16 strings (compressed)
        "actions": rng.integers(0, 6, size=(n, 2)).astype(np.int8),
        "rewards": rng.random(n).astype(np.float32),
        "worker": np.full(n, 7, dtype=np.int32),
        "big": rng.integers(-999, 999, size=5000).astype(np.int16),  # > 4096 numbers (compressed)
    }, {"kind": "human", "layout": LAYOUT, "split": "train", "transitions": n, "workers": [7]})
    misc = TrajectorySet("rollouts/misc", {
        "grid": np.array([["a", "bé"], ["", "x\ny\t\"z\"\\"]]),  # numpy unicode, 2-D, an empty string
        "flags": np.array([True, False, True]),
        "values": np.array([0.5, np.nan, -np.inf, 1e-300]),
        "scalar": np.array(3.25),
        "one": np.array(["only"], dtype=object),
    }, {})
    return {t.id: t for t in (human, misc)}


def assert_arrays_equal(got: np.ndarray, want: np.ndarray) -> None:
    want = np.asarray(want)
    assert got.shape == want.shape
    if want.dtype.kind in "OU":
        assert got.dtype == object
        assert [str(x) for x in got.reshape(-1)] == [str(x) for x in want.reshape(-1)]
    else:
        assert got.dtype == want.dtype
        assert np.array_equal(got, want, equal_nan=want.dtype.kind == "f")


def names_file(exc: pytest.ExceptionInfo, path: Path) -> bool:
    return str(path) in str(exc.value)


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --------------------------------------------------------------------------------------------
# a zoo written once for the module (tests that damage it work on copies)
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def built(tmp_path_factory):
    path = tmp_path_factory.mktemp("zoo") / "zoo.h5"
    stats = play_stats()
    records, nets = {}, {}
    for i, kind in enumerate(KINDS):
        for j, arch in enumerate(ARCHS):
            encoding = ENCODINGS[(i + j) % 2]
            net = make_net(arch, encoding, seed=10 * i + j)
            s = dict(stats)
            if kind == "bc":
                s["heldout"] = {"split": "test", "samples": 500, "accuracy": 0.41, "majority_accuracy": 0.3}
            rec = record_of(net, policy_id(kind, arch), encoding, provenance(kind, seed=i), s)
            records[rec.id], nets[rec.id] = rec, net
    trajs = trajectory_sets()
    with ZooWriter(path) as w:
        for rec in records.values():
            w.put(rec)
        for ts in trajs.values():
            w.put_trajectories(ts)
    return {"path": path, "records": records, "nets": nets, "trajs": trajs}


@pytest.fixture
def zoo_copy(built, tmp_path) -> Path:
    path = tmp_path / "copy.h5"
    shutil.copyfile(built["path"], path)
    return path


# --------------------------------------------------------------------------------------------
# round trips
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("arch", ARCHS)
@pytest.mark.parametrize("kind", KINDS)
def test_policy_round_trip(built, kind, arch):
    want = built["records"][policy_id(kind, arch)]
    with Zoo(built["path"]) as z:
        got = z.policy(want.id)
    assert got.id == want.id
    assert got.architecture == want.architecture and got.architecture["class"] == arch
    assert got.encoding == want.encoding
    assert got.provenance == want.provenance and got.kind == kind and got.layout == LAYOUT
    assert got.checkpoint == CHECKPOINT_OF[kind]
    assert got.stats == want.stats
    assert sorted(got.params) == sorted(want.params) == sorted(built["nets"][want.id].state_dict())
    for name, arr in want.params.items():
        assert got.params[name].dtype == arr.dtype and got.params[name].shape == arr.shape
        assert np.array_equal(got.params[name], arr)
    net, original = got.network(), built["nets"][want.id].eval()
    assert type(net) is type(original) and not net.training
    obs = torch.rand((7, *OBS_SHAPE[want.encoding]), generator=torch.Generator().manual_seed(1)) * 2
    with torch.no_grad():
        assert torch.equal(net(obs), original(obs))
        assert net(obs).shape == (7, policies.N_ACTIONS)


def test_mlp_architecture_record_fields(built):
    arch = built["records"][policy_id("sp", "mlp")].architecture
    assert arch == {"class": "mlp", "obs_shape": [5, 5, 26], "hidden": [16, 8], "activation": "tanh", "n_actions": 6}
    assert built["records"][policy_id("sp", "uniform")].architecture == {"class": "uniform", "n_actions": 6}
    assert policies.ARCHITECTURES == {"mlp": MLPPolicy, "uniform": UniformPolicy,
                                      "categorical": policies.CategoricalPolicy, "hsp-cnn": policies.HSPCNNPolicy,
                                      "dop-gru": policies.RecurrentActorPolicy, "script": ScriptedPolicy}
    assert built["records"][policy_id("sp", "categorical")].architecture == {"class": "categorical", "n_actions": 6}


def test_summary_ids_and_contains(built):
    records = built["records"]
    with Zoo(built["path"]) as z:
        assert z.ids() == sorted(records)
        assert z.trajectory_ids() == sorted(built["trajs"])
        for rid, rec in records.items():
            assert rid in z
            s = z.summary(rid)
            assert s == {"id": rid, "architecture": rec.architecture, "encoding": rec.encoding,
                         "provenance": rec.provenance, "stats": rec.stats,
                         "n_params": sum(int(a.size) for a in rec.params.values())}
        assert z.summary(policy_id("hsp", "uniform"))["n_params"] == 0
        hsp = records[policy_id("hsp", "mlp")]
        n_in = int(np.prod(OBS_SHAPE[hsp.encoding]))
        assert z.summary(hsp.id)["n_params"] == n_in * 16 + 16 + 16 * 8 + 8 + 8 * 6 + 6
        assert f"{LAYOUT}/nobody/final" not in z
        assert f"human/{LAYOUT}/train" not in z  # a trajectory set is not a policy
        with pytest.raises(ZooError) as exc:
            z.policy(f"{LAYOUT}/nobody/final")
        assert names_file(exc, built["path"]) and policy_id("bc", "mlp") in str(exc.value)
        with pytest.raises(ZooError) as exc:
            z.trajectories("human/nowhere")
        assert names_file(exc, built["path"])


def test_trajectory_round_trip(built):
    with Zoo(built["path"]) as z:
        for tid, want in built["trajs"].items():
            got = z.trajectories(tid)
            assert got.id == tid and got.provenance == want.provenance
            assert sorted(got.arrays) == sorted(want.arrays)
            for name, arr in want.arrays.items():
                assert_arrays_equal(got.arrays[name], arr)
        states = z.trajectories(f"human/{LAYOUT}/train").arrays["states"]
        assert json.loads(states[3])["note"] == "café ☕ 𝄞"


def test_empty_zoo_replace_and_remove(tmp_path):
    path = tmp_path / "z.h5"
    with ZooWriter(path):
        pass
    with Zoo(path) as z:
        assert z.ids() == [] and z.trajectory_ids() == []
    first = record_of(make_net("mlp", "lossless", 1), "a/b", "lossless", provenance("sp"))
    second = record_of(make_net("mlp", "lossless", 2), "a/b", "lossless", provenance("mep"))
    with ZooWriter(path) as w:
        w.put(first)
        w.put_trajectories(TrajectorySet("a/t", {"x": np.arange(3)}))
    with ZooWriter(path) as w:
        w.put(second)  # same id: replaced
    with Zoo(path) as z:
        got = z.policy("a/b")
        assert got.kind == "mep" and np.array_equal(got.params["head.weight"], second.params["head.weight"])
        assert z.ids() == ["a/b"] and z.trajectory_ids() == ["a/t"]
    with ZooWriter(path) as w:
        w.remove("a/b")
        w.remove("a/t")
        with pytest.raises(ZooError) as exc:
            w.remove("a/b")
        assert names_file(exc, path)
    with Zoo(path) as z:
        assert z.ids() == [] and z.trajectory_ids() == []


# --------------------------------------------------------------------------------------------
# the file as docs/zoo-format.md describes it
# --------------------------------------------------------------------------------------------

def _json_string(s: str) -> str:
    """A JSON string the way the digest writes it (docs: Python's json with ASCII escapes)."""
    short = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\r": "\\r", "\t": "\\t", "\b": "\\b", "\f": "\\f"}
    out = []
    for ch in s:
        if ch in short:
            out.append(short[ch])
        elif " " <= ch <= "~":
            out.append(ch)
        else:
            units = ch.encode("utf-16-be")
            out.extend(f"\\u{int.from_bytes(units[k:k + 2], 'big'):04x}" for k in range(0, len(units), 2))
    return '"' + "".join(out) + '"'


def _shape_text(shape: tuple[int, ...]) -> str:
    return f"({shape[0]},)" if len(shape) == 1 else "(" + ", ".join(str(n) for n in shape) + ")"


def doc_digest(group: h5py.Group) -> str:
    """The entry's sha256, recomputed from the raw HDF5 contents by the recipe in docs/zoo-format.md."""
    a, eid = group.attrs, group.attrs["id"]
    if a["node"] == "policy":
        records = (f'{{"architecture": {a["architecture"]}, "encoding": "{a["encoding"]}", "id": "{eid}", '
                   f'"provenance": {a["provenance"]}, "stats": {a["stats"]}}}')
        datasets = group["params"]
    else:
        records = f'{{"id": "{eid}", "provenance": {a["provenance"]}}}'
        datasets = group
    h = hashlib.sha256(records.encode())
    for name in sorted(datasets, key=lambda n: n.encode()):
        d = datasets[name]
        h.update(name.encode())
        if d.attrs.get("text", False):
            values = [x.decode("utf-8") for x in np.asarray(d[()]).reshape(-1)]
            h.update(b"str" + _shape_text(d.shape).encode())
            h.update(("[" + ", ".join(_json_string(v) for v in values) + "]").encode())
        else:
            raw = np.asarray(d[()])
            h.update(raw.dtype.name.encode() + _shape_text(d.shape).encode())
            h.update(np.ascontiguousarray(raw, dtype=raw.dtype.newbyteorder("<")).tobytes())
    return h.hexdigest()


def test_json_string_escaping_matches_python_json():
    for s in ["plain", "é", "☕", "𝄞", '"q" \\ / \n\r\t\b\f', "\x00\x1f\x7f", ""]:
        assert _json_string(s) == json.dumps(s)


def test_file_layout_and_digest_follow_the_docs(built):
    with h5py.File(built["path"], "r") as f:
        assert dict(f.attrs) == {"format": FORMAT, "schema_version": SCHEMA_VERSION} and SCHEMA_VERSION == 1
        assert isinstance(f.attrs["format"], str) and f.attrs["schema_version"].dtype == np.int64
        assert sorted(f) == ["policies", "trajectories"]
        assert sorted(f["policies"]) == sorted(rid.replace("/", "|") for rid in built["records"])
        assert sorted(f["trajectories"]) == sorted(tid.replace("/", "|") for tid in built["trajs"])
        for rid, rec in built["records"].items():
            g = f["policies"][rid.replace("/", "|")]
            assert sorted(g.attrs) == ["architecture", "encoding", "id", "node", "provenance", "sha256", "stats"]
            assert all(isinstance(g.attrs[k], str) for k in g.attrs)
            assert g.attrs["node"] == "policy" and g.attrs["id"] == rid
            assert json.loads(g.attrs["architecture"]) == rec.architecture
            assert g.attrs["architecture"] == json.dumps(rec.architecture, sort_keys=True)
            assert list(g) == ["params"] and sorted(g["params"]) == sorted(built["nets"][rid].state_dict())
            for name, d in g["params"].items():
                assert d.dtype == np.float32 and d.dtype.byteorder in "<=" and d.shape == rec.params[name].shape
            assert len(g.attrs["sha256"]) == 64 and g.attrs["sha256"] == doc_digest(g)
        for tid, ts in built["trajs"].items():
            g = f["trajectories"][tid.replace("/", "|")]
            assert sorted(g.attrs) == ["id", "node", "provenance", "sha256"] and g.attrs["node"] == "trajectories"
            assert sorted(g) == sorted(ts.arrays)
            for name, arr in ts.arrays.items():
                d = g[name]
                if np.asarray(arr).dtype.kind in "OU":
                    assert d.attrs["text"] and d.dtype.kind == "S"  # UTF-8 bytes, fixed width
                else:
                    assert "text" not in d.attrs and d.dtype == np.asarray(arr).dtype
            assert g.attrs["sha256"] == doc_digest(g)
        # nothing in the file needs code to read: no object references, opaque or compound types
        def plain(name, obj):
            if isinstance(obj, h5py.Dataset):
                assert obj.dtype.kind in "biufS", name
        f.visititems(plain)


def test_documented_digest_vectors(tmp_path):
    """The two test vectors printed in docs/zoo-format.md."""
    path = tmp_path / "v.h5"
    with ZooWriter(path) as w:
        w.put(PolicyRecord("cramped_room/random/final", {"class": "uniform", "n_actions": 6}, "lossless", {},
                           {"kind": "scripted", "layout": "cramped_room"}, {}))
        w.put_trajectories(TrajectorySet("demo/t", {"actions": np.array([[4, 5], [0, 1]], dtype=np.int8),
                                                    "states": np.array(['{"timestep": 0}', "café"], dtype=object)},
                                         {"kind": "human"}))
    policy_bytes = (b'{"architecture": {"class": "uniform", "n_actions": 6}, "encoding": "lossless", '
                    b'"id": "cramped_room/random/final", "provenance": {"kind": "scripted", "layout": "cramped_room"}, '
                    b'"stats": {}}')
    traj_bytes = (b'{"id": "demo/t", "provenance": {"kind": "human"}}actionsint8(2, 2)\x04\x05\x00\x01'
                  b'statesstr(2,)["{\\"timestep\\": 0}", "caf\\u00e9"]')
    policy_hex = "f7945bfef898e720e7014820febb3ca79a6714df9dc12956c42d12f1a41c26a4"
    traj_hex = "bc84196f560a0494851c08b5421385f8286e5adddec57b61c2456260fea00a18"
    assert hashlib.sha256(policy_bytes).hexdigest() == policy_hex
    assert hashlib.sha256(traj_bytes).hexdigest() == traj_hex
    with h5py.File(path, "r") as f:
        assert f["policies/cramped_room|random|final"].attrs["sha256"] == policy_hex
        assert f["trajectories/demo|t"].attrs["sha256"] == traj_hex
    with Zoo(path) as z:
        assert z.trajectories("demo/t").arrays["states"][1] == "café"


# --------------------------------------------------------------------------------------------
# refusals
# --------------------------------------------------------------------------------------------

def test_zoo_error_is_a_concord_error():
    assert issubclass(ZooError, ConcordError)


def test_refuses_a_file_that_is_not_hdf5(tmp_path):
    path = tmp_path / "noise.h5"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(ZooError) as exc:
        Zoo(path)
    assert names_file(exc, path)
    with pytest.raises(ZooError) as exc, ZooWriter(path):  # a writer refuses to build on it, leaving nothing
        pass
    assert names_file(exc, path) and listing(tmp_path) == ["noise.h5"]


def test_refuses_a_missing_file(tmp_path):
    with pytest.raises(ZooError) as exc:
        Zoo(tmp_path / "none.h5")
    assert names_file(exc, tmp_path / "none.h5")


def test_refuses_a_truncated_zoo(zoo_copy):
    os.truncate(zoo_copy, zoo_copy.stat().st_size // 2)
    with pytest.raises(ZooError) as exc, Zoo(zoo_copy) as z:
        for rid in z.ids():
            z.policy(rid)
    assert names_file(exc, zoo_copy)
    with pytest.raises(ZooError), ZooWriter(zoo_copy):
        pass
    assert listing(zoo_copy.parent) == [zoo_copy.name]


def test_refuses_hdf5_without_the_format_attribute(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("policies/x", data=np.arange(3))
        f.attrs["schema_version"] = 1
    with pytest.raises(ZooError) as exc:
        Zoo(path)
    assert names_file(exc, path) and "format" in str(exc.value)


def test_refuses_a_newer_schema_version(zoo_copy):
    with h5py.File(zoo_copy, "r+") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    before = zoo_copy.read_bytes()
    with pytest.raises(ZooError) as exc:
        Zoo(zoo_copy)
    assert names_file(exc, zoo_copy) and str(SCHEMA_VERSION + 1) in str(exc.value)
    with pytest.raises(ZooError), ZooWriter(zoo_copy):
        pass
    assert zoo_copy.read_bytes() == before and listing(zoo_copy.parent) == [zoo_copy.name]


def _group(f: h5py.File, entry_id: str, root: str = "policies") -> h5py.Group:
    return f[root][entry_id.replace("/", "|")]


def test_refuses_a_tampered_weight(zoo_copy):
    rid = policy_id("mep", "mlp")
    with h5py.File(zoo_copy, "r+") as f:
        d = _group(f, rid)["params"]["body.0.weight"]
        d[3, 4] = d[3, 4] + np.float32(1e-3)
    with Zoo(zoo_copy) as z:
        with pytest.raises(ZooError) as exc:
            z.policy(rid)
        assert names_file(exc, zoo_copy) and "checksum" in str(exc.value) and rid in str(exc.value)
        z.policy(policy_id("mep", "uniform"))  # the other entries are fine


@pytest.mark.parametrize("attr", ["provenance", "architecture", "stats", "encoding"])
def test_refuses_a_tampered_record(zoo_copy, attr):
    rid = policy_id("sp", "mlp")
    with h5py.File(zoo_copy, "r+") as f:
        g = _group(f, rid)
        if attr == "encoding":
            g.attrs[attr] = "lossless20"
        elif attr == "architecture":  # a record that still describes the stored arrays: only the digest tells
            g.attrs[attr] = json.dumps({**json.loads(g.attrs[attr]), "activation": "relu"}, sort_keys=True)
        else:
            g.attrs[attr] = json.dumps({**json.loads(g.attrs[attr]), "seed": 99}, sort_keys=True)
    with Zoo(zoo_copy) as z, pytest.raises(ZooError) as exc:
        z.policy(rid)
    assert names_file(exc, zoo_copy) and "checksum" in str(exc.value)


def test_refuses_tampered_trajectories(zoo_copy):
    tid = f"human/{LAYOUT}/train"
    with h5py.File(zoo_copy, "r+") as f:
        d = _group(f, tid, "trajectories")["actions"]
        d[0, 0] = (int(d[0, 0]) + 1) % 6
    with Zoo(zoo_copy) as z, pytest.raises(ZooError) as exc:
        z.trajectories(tid)
    assert names_file(exc, zoo_copy) and "checksum" in str(exc.value)


def test_unknown_class_is_refused_even_with_a_matching_digest(zoo_copy):
    """A forged entry whose sha256 was recomputed still gets no code run: the class must be registered."""
    rid = policy_id("sp", "uniform")
    with h5py.File(zoo_copy, "r+") as f:
        g = _group(f, rid)
        g.attrs["architecture"] = json.dumps({"class": "nope", "n_actions": 6})
        g.attrs["sha256"] = doc_digest(g)
    with Zoo(zoo_copy) as z, pytest.raises(ZooError) as exc:
        z.policy(rid)
    assert names_file(exc, zoo_copy) and "'nope'" in str(exc.value) and "mlp, script, uniform" in str(exc.value)


def test_wrong_shape_is_refused_even_with_a_matching_digest(zoo_copy):
    rid = policy_id("bc", "mlp")
    with h5py.File(zoo_copy, "r+") as f:
        g = _group(f, rid)
        del g["params"]["head.bias"]
        g["params"].create_dataset("head.bias", data=np.zeros(7, np.float32))
        g.attrs["sha256"] = doc_digest(g)
    with Zoo(zoo_copy) as z, pytest.raises(ZooError) as exc:
        z.policy(rid)
    assert names_file(exc, zoo_copy) and "head.bias" in str(exc.value) and "(7,)" in str(exc.value)


def test_build_refuses_unknown_classes():
    with pytest.raises(ConcordError) as exc:
        build({"class": "nope"})
    assert "'nope'" in str(exc.value) and "known: categorical, dop-gru, hsp-cnn, mlp, script, uniform" in str(exc.value)
    for bad in (None, [], {"n_actions": 6}, {"class": 3}):
        with pytest.raises(ConcordError):
            build(bad)
    with pytest.raises(ConcordError, match="hidden"):
        build({"class": "mlp", "obs_shape": [5, 5, 26], "activation": "tanh", "n_actions": 6})
    with pytest.raises(ConcordError, match="positive"):
        build({"class": "mlp", "obs_shape": [5, -5, 26], "hidden": [4], "activation": "tanh", "n_actions": 6})
    with pytest.raises(ConcordError, match="activation"):
        build({"class": "mlp", "obs_shape": [5, 5, 26], "hidden": [4], "activation": "gelu", "n_actions": 6})


def test_load_arrays_checks_names_and_shapes():
    net = MLPPolicy((5, 5, 26), (8,))
    arrays = to_arrays(net)
    missing = {k: v for k, v in arrays.items() if k != "body.0.bias"}
    with pytest.raises(ConcordError, match=r"where: array 'body.0.bias' is missing"):
        load_arrays(MLPPolicy((5, 5, 26), (8,)), missing, "where")
    wrong = {**arrays, "head.weight": np.zeros((6, 9), np.float32)}
    with pytest.raises(ConcordError, match=r"'head.weight' has shape \(6, 9\), expected \(6, 8\)"):
        load_arrays(MLPPolicy((5, 5, 26), (8,)), wrong)
    with pytest.raises(ConcordError, match="unexpected array 'extra'"):
        load_arrays(MLPPolicy((5, 5, 26), (8,)), {**arrays, "extra": np.zeros(1)})
    with pytest.raises(ConcordError, match="unexpected array"):
        load_arrays(UniformPolicy(), arrays)
    filled = load_arrays(MLPPolicy((5, 5, 26), (8,)), arrays)
    assert all(torch.equal(filled.state_dict()[k], net.state_dict()[k]) for k in arrays)


BAD_IDS = ["../x", "a//b", "", "a b", "x/..", "./x", "/a", "a/", "a|b", "a\\b", "é"]


@pytest.mark.parametrize("bad", BAD_IDS)
def test_invalid_ids_are_refused(built, tmp_path, bad):
    with pytest.raises(ZooError) as exc:
        check_id(bad)
    assert repr(bad) in str(exc.value)
    with ZooWriter(tmp_path / "z.h5") as w:
        with pytest.raises(ZooError):
            w.put(uniform_record(bad))
        with pytest.raises(ZooError):
            w.put_trajectories(TrajectorySet(bad, {"x": np.arange(2)}))
    with Zoo(built["path"]) as z:
        with pytest.raises(ZooError):
            z.policy(bad)
        with pytest.raises(ZooError):
            z.trajectories(bad)
    with Zoo(tmp_path / "z.h5") as z:
        assert z.ids() == [] and z.trajectory_ids() == []


def test_non_string_id_is_refused():
    with pytest.raises(ZooError):
        check_id(3)


def test_valid_ids_are_accepted():
    for good in ("a", "coordination_ring/mep-3/final", "x.y+z_w-1/2", "..."):
        assert check_id(good) == good


def test_id_with_a_trailing_newline_is_refused():
    # BUG: _ID.match with '$' lets one trailing newline through ('$' also matches before a final '\n')
    with pytest.raises(ZooError):
        check_id("coordination_ring/sp/final\n")


@pytest.mark.parametrize("change, field", [
    ({"encoding": "pixels"}, "pixels"),
    ({"kind": "ppo"}, "ppo"),
    ({"kind": None}, "kind"),
    ({"checkpoint": "best"}, "best"),
    ({"layout": ""}, "layout"),
])
def test_put_refuses_invalid_records(tmp_path, change, field):
    path = tmp_path / "z.h5"
    rid = f"{LAYOUT}/sp/final"
    good = record_of(make_net("mlp", "lossless", 3), rid, "lossless", provenance("sp"))
    with ZooWriter(path) as w:
        w.put(good)
    enc = change.get("encoding", "lossless")
    prov = {**provenance("sp"), **{k: v for k, v in change.items() if k != "encoding"}}
    if prov.get("kind") is None:
        del prov["kind"]
    bad = record_of(make_net("mlp", "lossless", 4), rid, enc, prov)
    with ZooWriter(path) as w:
        with pytest.raises(ZooError) as exc:
            w.put(bad)
        assert field in str(exc.value) and rid in str(exc.value)
    with Zoo(path) as z:  # the refused record did not replace the stored one
        assert np.array_equal(z.policy(rid).params["head.weight"], good.params["head.weight"])


def test_put_refuses_bad_architectures_and_arrays(tmp_path):
    net = make_net("mlp", "lossless", 5)
    arrays = to_arrays(net)
    with ZooWriter(tmp_path / "z.h5") as w:
        with pytest.raises(ConcordError, match="'nope'"):
            w.put(PolicyRecord("a", {"class": "nope"}, "lossless", {}, provenance("sp")))
        with pytest.raises(ConcordError, match="missing"):
            w.put(PolicyRecord("a", net.architecture(), "lossless",
                               {k: v for k, v in arrays.items() if k != "head.bias"}, provenance("sp")))
        with pytest.raises(ConcordError, match="shape"):
            w.put(PolicyRecord("a", net.architecture(), "lossless", {**arrays, "head.bias": np.zeros(5)},
                               provenance("sp")))
    with Zoo(tmp_path / "z.h5") as z:
        assert z.ids() == []


def test_put_of_a_record_that_is_not_json_keeps_the_entry_it_would_replace(tmp_path):
    # BUG: put deletes the old group and writes attributes before json.dumps of provenance/stats can
    # fail, so a caller that catches the (plain TypeError) and carries on commits a half-written entry.
    path = tmp_path / "z.h5"
    with ZooWriter(path) as w:
        w.put(uniform_record("a/b"))
    with ZooWriter(path) as w, pytest.raises(Exception) as exc:
        w.put(uniform_record("a/b", seed=np.int64(3)))  # numpy ints are not JSON
    with Zoo(path) as z:
        assert z.policy("a/b").provenance == {"kind": "scripted", "layout": LAYOUT}
    assert isinstance(exc.value, ConcordError) and "a/b" in str(exc.value)  # one clear message naming the entry


def test_trajectory_array_name_with_a_slash_reads_back_or_is_refused(tmp_path):
    # BUG: put_trajectories accepts an array name with '/', h5py writes it as a nested group, and the
    # reader then refuses the whole set as damaged.
    path = tmp_path / "z.h5"
    try:
        with ZooWriter(path) as w:
            w.put_trajectories(TrajectorySet("t", {"obs/chef0": np.arange(4)}))
    except ZooError:
        return  # refusing it at write time is fine
    with Zoo(path) as z:
        assert np.array_equal(z.trajectories("t").arrays["obs/chef0"], np.arange(4))


def test_text_with_a_nul_is_refused_before_anything_is_written(tmp_path):
    # text is stored as fixed-width NUL-padded UTF-8, which cannot hold a NUL: the writer refuses it
    # (naming the array) instead of writing a set that would fail its own checksum
    path = tmp_path / "z.h5"
    with ZooWriter(path) as w:
        w.put_trajectories(TrajectorySet("t", {"s": np.array(["a", "b"], dtype=object)}))
    before = path.read_bytes()
    with pytest.raises(ZooError, match="'s'.*NUL"), ZooWriter(path) as w:
        w.put_trajectories(TrajectorySet("t", {"s": np.array(["a\x00", "b"], dtype=object)}))
    assert path.read_bytes() == before
    with Zoo(path) as z:
        assert list(z.trajectories("t").arrays["s"]) == ["a", "b"]


# --------------------------------------------------------------------------------------------
# writing: all or nothing, one writer at a time, crashes
# --------------------------------------------------------------------------------------------

def test_an_exception_in_the_writer_leaves_the_file_as_it_was(zoo_copy):
    before, files = zoo_copy.read_bytes(), listing(zoo_copy.parent)
    with pytest.raises(RuntimeError, match="boom"), ZooWriter(zoo_copy) as w:
        w.put(uniform_record(f"{LAYOUT}/new/final"))
        w.remove(policy_id("sp", "mlp"))
        raise RuntimeError("boom")
    assert zoo_copy.read_bytes() == before
    assert listing(zoo_copy.parent) == files == [zoo_copy.name]  # no temp copy, no lock file


def test_an_exception_in_the_first_writer_creates_no_file(tmp_path):
    with pytest.raises(KeyboardInterrupt), ZooWriter(tmp_path / "new.h5") as w:
        w.put(uniform_record())
        raise KeyboardInterrupt
    assert listing(tmp_path) == []


def test_a_second_writer_is_refused_while_the_first_holds_the_lock(zoo_copy):
    lock = zoo_copy.with_name(zoo_copy.name + ".lock")
    with ZooWriter(zoo_copy) as w:
        assert lock.exists() and lock.read_text().strip() == str(os.getpid())
        w.put(uniform_record(f"{LAYOUT}/first/final"))
        with pytest.raises(ZooError) as exc, ZooWriter(zoo_copy) as w2:
            w2.put(uniform_record(f"{LAYOUT}/second/final"))
        assert names_file(exc, zoo_copy) and str(lock) in str(exc.value)
        with Zoo(zoo_copy) as z:  # readers see the old file while the writer works
            assert f"{LAYOUT}/first/final" not in z
    assert not lock.exists()
    with ZooWriter(zoo_copy) as w2:
        w2.put(uniform_record(f"{LAYOUT}/second/final"))
    with Zoo(zoo_copy) as z:
        assert f"{LAYOUT}/first/final" in z and f"{LAYOUT}/second/final" in z
    assert listing(zoo_copy.parent) == [zoo_copy.name]


CHILD = textwrap.dedent("""
    import os, signal, sys
    from concordctl.teammates.policies import UniformPolicy, to_arrays
    from concordctl.teammates.store import PolicyRecord, ZooWriter

    net = UniformPolicy()
    with ZooWriter(sys.argv[1]) as w:
        w.put(PolicyRecord("coordination_ring/killed/final", net.architecture(), "lossless", to_arrays(net),
                           {"kind": "scripted", "layout": "coordination_ring"}))
        w.remove(sys.argv[2])
        w._f.flush()
        os.kill(os.getpid(), signal.SIGKILL)
""")


def test_a_killed_writer_leaves_the_old_zoo(built, zoo_copy):
    before = zoo_copy.read_bytes()
    gone = policy_id("sp", "mlp")
    proc = subprocess.run([sys.executable, "-c", CHILD, str(zoo_copy), gone], capture_output=True, text=True,
                          check=False, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert zoo_copy.read_bytes() == before
    with Zoo(zoo_copy) as z:
        assert z.ids() == sorted(built["records"]) and z.trajectory_ids() == sorted(built["trajs"])
        assert "coordination_ring/killed/final" not in z
        assert np.array_equal(z.policy(gone).params["head.weight"], built["records"][gone].params["head.weight"])
    lock = zoo_copy.with_name(zoo_copy.name + ".lock")
    assert lock.exists()  # nobody could remove it
    assert lock.read_text().strip() != str(os.getpid())  # the dead writer's pid
    # the next writer recovers the lock of the dead writer (its pid is gone) and removes its copy
    with ZooWriter(zoo_copy) as w:
        w.put(uniform_record(f"{LAYOUT}/after/final"))
    with Zoo(zoo_copy) as z:
        assert z.ids() == sorted([*built["records"], f"{LAYOUT}/after/final"])
    assert listing(zoo_copy.parent) == [zoo_copy.name]  # no lock, no temporary copy left


# --------------------------------------------------------------------------------------------
# Team and play
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def team_members():
    torch.manual_seed(7)
    return [UniformPolicy(), UniformPolicy(), MLPPolicy(OBS_SHAPE["lossless"], (16,))]


def test_play_pairs_members_and_is_deterministic(team_members):
    team0 = Team(team_members, ["lossless"] * 3)
    team1 = Team(team_members[::-1], ["lossless"] * 3)
    m0, m1 = np.array([0, 1, 2, 2, 1, 0, 2]), np.array([2, 0, 1, 0, 2, 1, 2])
    horizon = 25
    r = play(LAYOUT, team0, m0, team1, m1, horizon=horizon, seed=3)
    assert isinstance(r, PlayResult)
    assert r.pair.tolist() == np.stack([m0, m1], axis=1).tolist()
    assert r.sparse_return.shape == (7,) and r.shaped_return.shape == (7, 2)
    assert r.event_counts.shape == (7, 2, len(EVENT_NAMES))
    assert r.hsp_event_counts.shape == (7, 2, len(HSP_EVENT_NAMES))
    assert r.action_counts.shape == (7, 2, 6) and (r.action_counts.sum(-1) == horizon).all()
    again = play(LAYOUT, team0, m0, team1, m1, horizon=horizon, seed=3)
    for name in ("sparse_return", "shaped_return", "event_counts", "hsp_event_counts", "action_counts", "pair"):
        assert np.array_equal(getattr(r, name), getattr(again, name)), name
    other = play(LAYOUT, team0, m0, team1, m1, horizon=horizon, seed=4)
    assert not np.array_equal(r.action_counts, other.action_counts)


def test_stats_are_the_documented_record(team_members):
    team = Team(team_members, ["lossless"] * 3)
    r = play(LAYOUT, team, np.array([0, 1, 2]), team, np.array([2, 2, 0]), horizon=40, seed=1)
    s = r.stats()
    assert json.loads(json.dumps(s)) == s
    assert sorted(s) == ["action_distribution", "events_per_episode", "hsp_events_per_episode", "sparse_return"]
    assert sorted(s["sparse_return"]) == ["episodes", "mean", "std"] and s["sparse_return"]["episodes"] == 3
    assert s["sparse_return"]["mean"] == pytest.approx(float(r.sparse_return.mean()))
    assert list(s["action_distribution"]) == list(ACTION_NAMES)
    assert sum(s["action_distribution"].values()) == pytest.approx(1.0)
    assert set(s["events_per_episode"]) <= set(EVENT_NAMES)
    assert set(s["hsp_events_per_episode"]) <= set(HSP_EVENT_NAMES) and "STAY" in s["hsp_events_per_episode"]
    for per_chef in [*s["events_per_episode"].values(), *s["hsp_events_per_episode"].values()]:
        assert len(per_chef) == 2 and any(v > 0 for v in per_chef)


def test_members_loaded_from_the_zoo_play_like_the_originals(built):
    ids = [policy_id("sp", "mlp"), policy_id("scripted", "uniform"), policy_id("bc", "mlp")]
    with Zoo(built["path"]) as z:
        loaded = Team.from_records([z.policy(i) for i in ids])
    original = Team([built["nets"][i] for i in ids], [built["records"][i].encoding for i in ids])
    assert loaded.encodings == original.encodings == ["lossless", "lossless20", "lossless20"] and len(loaded) == 3
    m0, m1 = np.array([0, 1, 2, 0]), np.array([2, 0, 1, 1])
    a = play(LAYOUT, loaded, m0, loaded, m1, horizon=20, seed=9)
    b = play(LAYOUT, original, m0, original, m1, horizon=20, seed=9)
    assert np.array_equal(a.action_counts, b.action_counts) and np.array_equal(a.event_counts, b.event_counts)


def test_greedy_act_is_the_argmax_of_each_members_network():
    torch.manual_seed(11)
    nets = [UniformPolicy(), MLPPolicy(OBS_SHAPE["lossless"], (32,)), MLPPolicy(OBS_SHAPE["lossless20"], (8, 8)),
            UniformPolicy()]
    team = Team(nets, ["lossless", "lossless", "lossless20", "lossless20"])
    rng = np.random.default_rng(5)
    members = rng.permutation(np.repeat(np.arange(4), 5))
    B = members.size
    obs = {k: rng.normal(size=(B, 2, *OBS_SHAPE[k])).astype(np.float32) for k in OBS_SHAPE}
    calls = []

    def encode(kind):
        calls.append(kind)
        return obs[kind]

    for seat in (0, 1):
        calls.clear()
        actions = team.act(encode, seat, members, torch.Generator().manual_seed(0), greedy=True)
        assert sorted(calls) == ["lossless", "lossless20"]  # each encoding computed once
        assert actions.shape == (B,) and actions.dtype == np.int64
        for b in range(B):
            m = members[b]
            with torch.no_grad():
                logits = nets[m](torch.from_numpy(obs[team.encodings[m]][b:b + 1, seat]))[0]
            assert actions[b] == int(logits.argmax())
        assert (actions[members == 0] == 0).all()  # ties (a uniform policy) go to the first action
        mlp = np.isin(members, [1, 2])
        sampled = team.act(encode, seat, members, torch.Generator().manual_seed(0))
        assert ((0 <= sampled) & (sampled < 6)).all() and sampled.shape == (B,)
        assert not np.array_equal(sampled[~mlp], actions[~mlp])  # uniform members do sample
    with pytest.raises(ValueError):
        Team(nets, ["lossless"])
