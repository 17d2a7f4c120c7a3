"""Policy architectures that a zoo can hold, and their weights as plain arrays.

A stored policy is a JSON architecture record (``{"class": "mlp", ...}``) plus named arrays.
Loading builds the class named in the record from :data:`ARCHITECTURES` (never code from the
file) and fills it with the arrays after checking every name and shape.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from concordctl.compact import sequential
from concordctl.errors import ConcordError

N_ACTIONS = 6
# Bounds on what an architecture record may ask for, checked before anything is allocated (a zoo
# entry is untrusted input): every size field, the number of layers, and the parameter count.
MAX_PARAMS = 25_000_000      # 100 MB of float32; the zoo's policies have 0.1-2M
MAX_WIDTH = 1 << 16          # a hidden width, a channel count, an observation dimension
MAX_LAYERS = 32              # hidden layers, convolutions, extra linear layers
MAX_ACTIONS = 1024
ARCHITECTURES: dict[str, type["PolicyNet"]] = {}


def register(name: str) -> Callable[[type["PolicyNet"]], type["PolicyNet"]]:
    def deco(cls: type[PolicyNet]) -> type[PolicyNet]:
        cls.arch_class = name
        ARCHITECTURES[name] = cls
        return cls
    return deco


class PolicyNet(nn.Module):
    """A policy over the six Overcooked actions: observations ``[n, W, H, C]`` -> logits ``[n, 6]``."""

    arch_class = ""

    def architecture(self) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def from_architecture(cls, arch: dict[str, Any]) -> "PolicyNet":
        raise NotImplementedError

    def forward(self, obs: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError


def _require(arch: dict, key: str, kind: type | tuple, where: str) -> Any:
    if key not in arch:
        raise ConcordError(f"{where}: architecture record has no {key!r}")
    value = arch[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise ConcordError(f"{where}: architecture field {key!r} has the wrong type ({type(value).__name__})")
    if isinstance(value, int) and key == "n_actions" and not 1 <= value <= MAX_ACTIONS:
        raise ConcordError(f"{where}: architecture field 'n_actions' is {value}; allowed: 1 to {MAX_ACTIONS}")
    if isinstance(value, int) and key != "n_actions" and not 0 <= value <= MAX_WIDTH:
        raise ConcordError(f"{where}: architecture field {key!r} is {value}; allowed: 0 to {MAX_WIDTH}")
    if isinstance(value, list):
        if len(value) > MAX_LAYERS:
            raise ConcordError(f"{where}: architecture field {key!r} has {len(value)} entries; allowed: at most "
                               f"{MAX_LAYERS}")
        if not all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= MAX_WIDTH for v in value):
            raise ConcordError(f"{where}: architecture field {key!r} must be a list of positive integers, each at most {MAX_WIDTH}")
    return value


ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


@register("mlp")
class MLPPolicy(PolicyNet):
    """A multilayer perceptron on the flattened observation."""

    def __init__(self, obs_shape: tuple[int, ...], hidden: tuple[int, ...] = (64, 64), activation: str = "tanh",
                 n_actions: int = N_ACTIONS):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ConcordError(f"activation {activation!r} is not one of {', '.join(ACTIVATIONS)}")
        self.obs_shape = tuple(int(d) for d in obs_shape)
        self.hidden = tuple(int(h) for h in hidden)
        self.activation = activation
        self.n_actions = int(n_actions)
        layers: list[nn.Module] = []
        width = int(np.prod(self.obs_shape))
        for h in self.hidden:
            layers += [nn.Linear(width, h), ACTIVATIONS[activation]()]
            width = h
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(width, self.n_actions)

    def architecture(self) -> dict[str, Any]:
        return {"class": "mlp", "obs_shape": list(self.obs_shape), "hidden": list(self.hidden),
                "activation": self.activation, "n_actions": self.n_actions}

    @classmethod
    def from_architecture(cls, arch: dict[str, Any], where: str = "policy") -> "MLPPolicy":
        obs_shape = _require(arch, "obs_shape", list, where)
        hidden = _require(arch, "hidden", list, where)
        if not all(isinstance(v, int) and v > 0 for v in obs_shape + hidden):
            raise ConcordError(f"{where}: 'obs_shape' and 'hidden' must be lists of positive integers")
        return cls(tuple(obs_shape), tuple(hidden), _require(arch, "activation", str, where),
                   _require(arch, "n_actions", int, where))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(obs.reshape(obs.shape[0], -1)))

    def features(self, x: torch.Tensor, cols: torch.Tensor | None = None) -> torch.Tensor:
        """The last hidden layer for flattened observations ``x`` ``[n, D]``.  With ``cols`` (feature
        indices, increasing), ``x`` ``[n, len(cols)]`` holds only those features and every other one
        is zero: the same result as the full ``x``, with the first layer's cost cut to
        ``len(cols) / D`` (a lossless encoding is mostly features that are zero all episode long,
        e.g. a chef on a counter cell).  Gradients reach the full weight, with zeros in the columns
        left out, as they would from the full ``x``."""
        if cols is not None and not self.hidden:  # the head is the first layer: put the columns back
            full = x.new_zeros(x.shape[0], int(np.prod(self.obs_shape)))
            full[:, cols] = x
            return full
        return sequential(self.body, x, cols)

    def logits_on(self, x: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
        """``forward`` of flattened observations given as their ``cols`` features only (see
        :meth:`features`)."""
        return self.head(self.features(x, cols))


@register("uniform")
class UniformPolicy(PolicyNet):
    """A scripted teammate that picks every action with the same probability (no weights)."""

    def __init__(self, n_actions: int = N_ACTIONS):
        super().__init__()
        self.n_actions = int(n_actions)

    def architecture(self) -> dict[str, Any]:
        return {"class": "uniform", "n_actions": self.n_actions}

    @classmethod
    def from_architecture(cls, arch: dict[str, Any], where: str = "policy") -> "UniformPolicy":
        return cls(_require(arch, "n_actions", int, where))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros(obs.shape[0], self.n_actions, dtype=torch.float32)


@register("categorical")
class CategoricalPolicy(PolicyNet):
    """A scripted teammate that ignores the state and picks actions with fixed probabilities
    (``softmax(logits)``, the one stored array); e.g. a lazy partner that mostly stays."""

    def __init__(self, n_actions: int = N_ACTIONS, logits: Any = None):
        super().__init__()
        self.n_actions = int(n_actions)
        init = torch.zeros(self.n_actions) if logits is None else torch.as_tensor(logits, dtype=torch.float32)
        self.logits = nn.Parameter(init.clone(), requires_grad=False)

    def architecture(self) -> dict[str, Any]:
        return {"class": "categorical", "n_actions": self.n_actions}

    @classmethod
    def from_architecture(cls, arch: dict[str, Any], where: str = "policy") -> "CategoricalPolicy":
        return cls(_require(arch, "n_actions", int, where))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.logits.expand(obs.shape[0], self.n_actions)


@register("hsp-cnn")
class HSPCNNPolicy(PolicyNet):
    """HSP's non-recurrent CNN actor (``R_Actor`` with ``CNNBase``), with HSP's state-dict names, so an
    HSP actor checkpoint loads without renaming.

    The observation ``[n, W, H, C]`` (raw encoding values: HSP's wrapper multiplies by 255 and the
    network divides by 255) is permuted to ``[n, C, W, H]``; then ``base.cnn``: a 3x3 / stride 1 /
    pad 1 convolution and a ReLU per entry of ``conv_channels`` (indices 0, 2, 4), Flatten,
    Linear(``conv_channels[-1] * W * H`` -> ``hidden``), ReLU, LayerNorm, and ``layer_n`` times
    Linear(``hidden`` -> ``hidden``), ReLU, LayerNorm; and the head ``act.action_out.linear``.
    """

    def __init__(self, obs_shape: tuple[int, ...], conv_channels: tuple[int, ...] = (32, 64, 32), hidden: int = 64,
                 layer_n: int = 2, n_actions: int = N_ACTIONS):
        super().__init__()
        if len(obs_shape) != 3:
            raise ConcordError(f"hsp-cnn: obs_shape must be [W, H, C], got {list(obs_shape)}")
        self.obs_shape = tuple(int(d) for d in obs_shape)
        self.conv_channels = tuple(int(c) for c in conv_channels)
        self.hidden, self.layer_n, self.n_actions = int(hidden), int(layer_n), int(n_actions)
        W, H, width = self.obs_shape
        layers: list[nn.Module] = []
        for ch in self.conv_channels:
            layers += [nn.Conv2d(width, ch, kernel_size=3, stride=1, padding=1), nn.ReLU()]
            width = ch
        layers += [nn.Flatten(), nn.Linear(width * W * H, self.hidden), nn.ReLU(), nn.LayerNorm(self.hidden)]
        for _ in range(self.layer_n):
            layers += [nn.Linear(self.hidden, self.hidden), nn.ReLU(), nn.LayerNorm(self.hidden)]
        self.base = nn.ModuleDict({"cnn": nn.Sequential(*layers)})
        self.act = nn.ModuleDict({"action_out": nn.ModuleDict({"linear": nn.Linear(self.hidden, self.n_actions)})})

    def architecture(self) -> dict[str, Any]:
        return {"class": "hsp-cnn", "obs_shape": list(self.obs_shape), "conv_channels": list(self.conv_channels),
                "hidden": self.hidden, "layer_n": self.layer_n, "n_actions": self.n_actions}

    @classmethod
    def from_architecture(cls, arch: dict[str, Any], where: str = "policy") -> "HSPCNNPolicy":
        obs_shape = _require(arch, "obs_shape", list, where)
        channels = _require(arch, "conv_channels", list, where)
        hidden, layer_n = _require(arch, "hidden", int, where), _require(arch, "layer_n", int, where)
        if len(obs_shape) != 3 or not channels or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0
                                                          for v in obs_shape + channels + [hidden]):
            raise ConcordError(f"{where}: 'obs_shape' must be [W, H, C] and 'conv_channels', 'hidden' positive "
                               "integers")
        if not 0 <= layer_n <= MAX_LAYERS:
            raise ConcordError(f"{where}: 'layer_n' is {layer_n}; allowed: 0 to {MAX_LAYERS}")
        return cls(tuple(obs_shape), tuple(channels), hidden, layer_n, _require(arch, "n_actions", int, where))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.base["cnn"](obs.permute(0, 3, 1, 2))
        return self.act["action_out"]["linear"](x)


@register("dop-gru")
class RecurrentActorPolicy(PolicyNet):
    """One agent of a DOP team trained on a combat map: DOP's GRU actor (fc, ReLU, GRU cell, fc) on
    the unit's SMAC observation, the one-hot of its previous action and the one-hot of its ally index.

    Unlike the Overcooked policies it is stateful: :meth:`step` maps ``(obs [n, obs_dim], previous
    action [n] (-1: none), ally index, hidden [n, H])`` to ``(logits [n, A], hidden)``.  The array
    names are the learners' actor parameter names (``fc1.weight``, ``gru.weight_ih``, ...)."""

    recurrent = True

    def __init__(self, obs_dim: int, n_actions: int, n_agents: int, hidden: int = 64):
        super().__init__()
        self.obs_dim, self.n_actions, self.n_agents, self.hidden = obs_dim, n_actions, n_agents, hidden
        self.fc1 = nn.Linear(obs_dim + n_actions + n_agents, hidden)
        self.gru = nn.GRUCell(hidden, hidden)
        self.fc2 = nn.Linear(hidden, n_actions)

    def architecture(self) -> dict[str, Any]:
        return {"class": self.arch_class, "obs_dim": self.obs_dim, "n_actions": self.n_actions,
                "n_agents": self.n_agents, "hidden": self.hidden}

    @classmethod
    def from_architecture(cls, arch: dict[str, Any], where: str = "policy") -> "RecurrentActorPolicy":
        dims = [_require(arch, k, int, where) for k in ("obs_dim", "n_actions", "n_agents", "hidden")]
        if min(dims) < 1:
            raise ConcordError(f"{where}: architecture sizes must be positive, got {dims}")
        return cls(*dims)

    def initial_state(self, n: int) -> torch.Tensor:
        return torch.zeros(n, self.hidden)

    def step(self, obs: torch.Tensor, prev_action: torch.Tensor, agent: int,
             h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = obs.shape[0]
        prev = torch.zeros(n, self.n_actions)
        has = prev_action >= 0
        prev[has, prev_action[has]] = 1.0
        ident = torch.zeros(n, self.n_agents)
        ident[:, agent] = 1.0
        x = torch.relu(self.fc1(torch.cat([obs, prev, ident], -1)))
        h = self.gru(x, h)
        return self.fc2(h), h

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        raise ConcordError("a dop-gru policy is recurrent: call step(obs, prev_action, agent, hidden)")


def _class(arch: Any, where: str) -> type[PolicyNet]:
    if not isinstance(arch, dict) or not isinstance(arch.get("class"), str):
        raise ConcordError(f"{where}: architecture record must be an object with a 'class'")
    cls = ARCHITECTURES.get(arch["class"])
    if cls is None:
        raise ConcordError(f"{where}: unknown architecture class {arch['class']!r}; known: "
                           f"{', '.join(sorted(ARCHITECTURES))}")
    return cls


def expected_arrays(arch: Any, where: str = "policy") -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
    """The arrays (state-dict name -> shape, dtype) the network of ``arch`` holds, found without
    allocating it (built on torch's ``meta`` device); refuses a record whose fields are out of
    range or whose parameter count is above :data:`MAX_PARAMS`."""
    cls = _class(arch, where)
    with torch.device("meta"):
        net = cls.from_architecture(arch, where)
    arrays = {k: (tuple(v.shape), v.dtype) for k, v in net.state_dict().items()}
    count = sum(int(np.prod(shape, dtype=object)) for shape, _ in arrays.values())
    if count > MAX_PARAMS:
        raise ConcordError(f"{where}: the architecture record asks for {count:,} parameters; allowed: at most "
                           f"{MAX_PARAMS:,}")
    return arrays


def build(arch: Any, where: str = "policy") -> PolicyNet:
    """The network an architecture record describes (a registered class, never code from a file),
    after checking its fields and size without allocating anything."""
    expected_arrays(arch, where)
    return _class(arch, where).from_architecture(arch, where)


def to_arrays(net: nn.Module) -> dict[str, np.ndarray]:
    """The network's parameters and buffers as float32/int arrays keyed by their state-dict names."""
    return {k: v.detach().cpu().numpy().copy() for k, v in net.state_dict().items()}


def load_arrays(net: nn.Module, arrays: dict[str, np.ndarray], where: str = "policy") -> nn.Module:
    """Fill ``net`` with ``arrays``; every name and shape must match, else one error naming the first."""
    expected = net.state_dict()
    missing = sorted(set(expected) - set(arrays))
    if missing:
        raise ConcordError(f"{where}: array {missing[0]!r} is missing")
    extra = sorted(set(arrays) - set(expected))
    if extra:
        raise ConcordError(f"{where}: unexpected array {extra[0]!r} for a {type(net).__name__}")
    for name, ref in expected.items():
        got = np.asarray(arrays[name])
        if got.dtype.kind not in "biuf" or got.dtype.fields is not None:
            raise ConcordError(f"{where}: array {name!r} has dtype {got.dtype}; allowed: numbers (float, integer, bool)")
        if tuple(got.shape) != tuple(ref.shape):
            raise ConcordError(f"{where}: array {name!r} has shape {tuple(got.shape)}, expected {tuple(ref.shape)}")
    net.load_state_dict({k: torch.as_tensor(np.asarray(v), dtype=expected[k].dtype) for k, v in arrays.items()})
    return net


# rule-based teammates register their class too (imported last: it builds on this module)
from concordctl.teammates import scripted as _scripted  # noqa: E402,F401
