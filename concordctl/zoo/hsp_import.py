"""Import actor checkpoints trained with HSP (Yu et al. 2023) and its descendants as zoo policies.

A checkpoint is what HSP saves with ``torch.save(actor.state_dict(), "actor.pt")`` for its
non-recurrent CNN ``R_Actor``: a plain dict from state-dict name to tensor.  It is read with
``torch.load(..., weights_only=True)``, which unpickles tensors and containers only; anything else
(a pickled module, an optimiser, arbitrary objects) is refused.  Every key and shape is checked
against :class:`concordctl.teammates.policies.HSPCNNPolicy` for the layout's size and encoding, and the
arrays are copied under their own names (the class uses HSP's module layout).

The encoding comes from the layout: HSP's 20-channel old-format encoding (``lossless20``) for
onion-only layouts such as random1 / unident_s8, the 26-channel ``lossless`` one for layouts with
tomatoes such as many_orders / unident_open.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from concordctl.errors import ConcordError
from concordctl.teammates.store import ZooError, check_id

FORMATS = ("hsp-ractor",)
_CHANNELS = {"lossless": 26, "lossless20": 20}


def check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise ConcordError(f"--format {fmt!r}: supported formats are {', '.join(FORMATS)}")
    return fmt


def encoding_for(layout) -> str:
    """The encoding HSP's actors read on a layout: ``lossless20`` when it is onion-only, else ``lossless``."""
    from concordctl.envs.overcooked import get_layout

    return "lossless" if get_layout(layout).has_tomatoes else "lossless20"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def stderr(values: np.ndarray) -> float | None:
    """The standard error of the mean of ``values`` (sample standard deviation / sqrt(n)); None for
    fewer than two values."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2:
        return None
    return float(values.std(ddof=1) / np.sqrt(values.size))


def read_state_dict(path: str | Path) -> dict[str, np.ndarray]:
    """The tensors of a plain PyTorch state dict file, as float32 arrays (nothing else is accepted)."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise ZooError(f"{path}: checkpoint file not found")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # UnpicklingError for foreign objects, RuntimeError / EOFError for damaged files
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
        raise ZooError(f"{path}: not a plain PyTorch state dict (torch.load with weights_only=True refused it: "
                       f"{first[:300]}); save the actor with torch.save(actor.state_dict(), file)") from None
    if not isinstance(obj, Mapping):
        raise ZooError(f"{path}: holds a {type(obj).__name__}, not a state dict (a mapping from parameter name to "
                       "tensor); save the actor with torch.save(actor.state_dict(), file)")
    out: dict[str, np.ndarray] = {}
    for key, value in obj.items():
        if not isinstance(key, str):
            raise ZooError(f"{path}: state dict key {key!r} is not a string")
        if not isinstance(value, torch.Tensor):
            raise ZooError(f"{path}: state dict entry {key!r} is a {type(value).__name__}, not a tensor")
        if not value.is_floating_point():
            raise ZooError(f"{path}: state dict entry {key!r} has dtype {value.dtype}, expected floating point")
        arr = value.detach().to(torch.float32).numpy().copy()
        if not np.isfinite(arr).all():
            raise ZooError(f"{path}: state dict entry {key!r} has non-finite values")
        out[key] = arr
    return out


def _shape_hint(key: str, got: tuple, want: tuple, W: int, H: int, C: int, encoding: str,
                also: str | None) -> str:
    """Why a shape may differ: another encoding, or a layout of another size."""
    if key == "base.cnn.0.weight" and len(got) == 4 and len(want) == 4 and got[1] != want[1]:
        fits = also is not None and _CHANNELS[also] == got[1]
        return (f"; the network reads {got[1]} channels, the encoding {encoding} has {C}"
                + (f" (trained on {also}? import with --encoding {also})" if fits else ""))
    if key == "base.cnn.7.weight" and len(got) == 2 and len(want) == 2 and got[1] != want[1]:
        return (f"; its input width {got[1]} is not {want[1]} = {want[1] // (W * H)} x {W} x {H}: a checkpoint for a "
                "layout of another size?")
    return ""


def check_state_dict(arrays: dict[str, np.ndarray], obs_shape: tuple[int, int, int], encoding: str,
                     where: str, also: str | None = None) -> None:
    """Refuse a state dict that does not fit HSP's CNN actor on this observation shape, naming the
    first missing key, wrong shape (in HSP's order) or unexpected key (``also``: another encoding
    the layout allows, suggested when the channels fit it)."""
    from concordctl.teammates.policies import HSPCNNPolicy

    W, H, C = obs_shape
    expected = {k: tuple(v.shape) for k, v in HSPCNNPolicy(obs_shape).state_dict().items()}
    for key, want in expected.items():
        if key not in arrays:
            suffix = "." + ".".join(key.split(".")[-2:])  # e.g. ".0.weight": the same layer under another prefix
            near = sorted(k for k in arrays if k.endswith(suffix) and k not in expected)
            hint = f" (it has {near[0]!r}: the layer under another module path)" if near else ""
            raise ZooError(f"{where}: not HSP's CNN R_Actor: key {key!r} is missing{hint}")
        got = tuple(arrays[key].shape)
        if got != want:
            raise ZooError(f"{where}: key {key!r} has shape {list(got)}, expected {list(want)} for a {W} x {H} layout "
                           f"with encoding {encoding}{_shape_hint(key, got, want, W, H, C, encoding, also)}")
    extra = [k for k in arrays if k not in expected]
    if extra:
        raise ZooError(f"{where}: not HSP's non-recurrent CNN R_Actor: unexpected key {extra[0]!r}"
                       f"{' (an RNN layer: recurrent actors are not supported)' if 'rnn' in extra[0] else ''}")


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", text).strip("._") or "policy"


def entry_ids(layout: str, files: Sequence[Path], name: str | None) -> list[str]:
    """``<layout>/<name>-<n>/final`` (n = 0, 1, ... in the order given) with a name, else
    ``<layout>/<file stem>/final``; duplicate stems are refused (give ``--name``)."""
    if name is not None:
        ids = [f"{layout}/{name}-{n}/final" for n in range(len(files))]
    else:
        ids = [f"{layout}/{_slug(Path(f).stem)}/final" for f in files]
        seen: dict[str, Path] = {}
        for f, i in zip(files, ids):
            if i in seen:
                raise ConcordError(f"{f} and {seen[i]} would both become {i}; name them with --name PREFIX "
                                   f"(ids {layout}/PREFIX-0/final, ...)")
            seen[i] = Path(f)
    for i in ids:
        check_id(i)
    return ids


def import_records(layout: str, files: Sequence[str | Path], name: str | None = None, fmt: str = "hsp-ractor",
                   encoding: str | None = None, episodes: int = 32, seed: int = 0, horizon: int = 400,
                   ids: Sequence[str] | None = None) -> list:
    """Zoo records (kind ``imported``, checkpoint ``final``) of HSP actor checkpoints, each with the
    stats of ``episodes`` sampled self-play games in our engine (as ``zoo build`` stores them, plus
    ``sparse_return.stderr``, the standard error of the mean, null for one episode).
    Ids as :func:`entry_ids` gives them, unless ``ids`` names them."""
    from concordctl.envs.overcooked import get_layout
    from concordctl.teammates.play import Team, self_play
    from concordctl.teammates.policies import HSPCNNPolicy, load_arrays
    from concordctl.teammates.store import PolicyRecord

    check_format(fmt)
    lay = get_layout(layout)
    encoding = encoding or encoding_for(lay)
    if encoding not in _CHANNELS:
        raise ConcordError(f"--encoding {encoding!r}: allowed values are {', '.join(_CHANNELS)}")
    if encoding == "lossless20" and lay.has_tomatoes:
        raise ConcordError(f"layout {lay.name!r} has tomatoes; the 20-channel encoding covers onion-only layouts")
    if not files:
        raise ConcordError("no checkpoint file given")
    files = [Path(f) for f in files]
    ids = [check_id(i) for i in ids] if ids is not None else entry_ids(lay.name, files, name)
    if len(ids) != len(files):
        raise ConcordError(f"{len(ids)} ids for {len(files)} checkpoint files")
    obs_shape = (lay.width, lay.height, _CHANNELS[encoding])
    also = None if lay.has_tomatoes else next(e for e in _CHANNELS if e != encoding)
    records = []
    for n, (path, entry) in enumerate(zip(files, ids)):
        arrays = read_state_dict(path)
        check_state_dict(arrays, obs_shape, encoding, f"{path}", also)
        net = load_arrays(HSPCNNPolicy(obs_shape), arrays, f"{path}").eval()
        result = self_play(lay.name, Team([net], [encoding]), 0, episodes=episodes, horizon=horizon, seed=seed + n)
        stats = result.stats()
        stats["sparse_return"]["stderr"] = stderr(result.sparse_return)
        prov: dict[str, Any] = {"kind": "imported", "format": fmt, "layout": lay.name, "checkpoint": "final",
                                "source_file": path.name, "source_sha256": sha256_file(path),
                                "stats_seed": seed + n}
        records.append(PolicyRecord(id=entry, architecture=net.architecture(), encoding=encoding,
                                    params=arrays, provenance=prov, stats=stats))
    return records
