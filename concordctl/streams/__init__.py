"""Stream specs: which teammates a continual learner meets, in what order (``docs/streams.md``).

    from concordctl.streams import load_stream, to_dict
    spec = load_stream("coord_ring")   # stream_specs/coord_ring.yaml, selectors expanded against its zoo
    for task in spec.tasks:            # TaskSpec(label="mep-0", ids=("coordination_ring/mep-0/final",)), ...
        ...
    config = {"stream": to_dict(spec)}  # plain JSON; from_dict(config["stream"]) gives spec back
"""

from concordctl.streams.spec import (
    BUILTIN_DIR,
    FAMILIES,
    EnvSpec,
    EvalSpec,
    Selector,
    StreamError,
    StreamSpec,
    TaskSpec,
    default_label,
    find_stream,
    from_dict,
    list_streams,
    load_stream,
    parse_budget,
    resolve,
    to_dict,
)

__all__ = [
    "BUILTIN_DIR", "FAMILIES", "EnvSpec", "EvalSpec", "Selector", "StreamError", "StreamSpec",
    "TaskSpec", "default_label", "find_stream", "from_dict", "list_streams", "load_stream", "parse_budget",
    "resolve", "to_dict",
]
