"""The perceptual GNG on the bus and in recordings (``cognition/graph``): round trip, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.bus import codec, keys, schemas
from pacavatar.msgs import PerceptualGraph


def test_round_trip_on_the_wire_keeps_shapes_and_dtypes() -> None:
    g = PerceptualGraph(1.5, "map", np.array([[0.1, 0.2], [0.3, 0.4]]), np.array([[0, 1]]), np.zeros((0, 2)))
    name, out = codec.decode(codec.encode(keys.COGNITION_GRAPH, g))
    assert name == "pacavatar.PerceptualGraph.v1" and isinstance(out, PerceptualGraph)
    assert np.array_equal(out.nodes, g.nodes) and out.edges.dtype == np.int64 and out.edges.tolist() == [[0, 1]]
    assert out.attention.shape == (0, 2) and out.frame_id == "map"


@pytest.mark.parametrize(
    "field,value",
    [
        ("nodes", [[0.1]]),
        ("nodes", [[0.1, "x"]]),
        ("edges", [[0, True]]),
        ("edges", [[0.5, 1]]),
        ("attention", "none"),
        ("nodes", [[float("inf"), 0]]),
    ],
)
def test_malformed_graphs_are_refused_naming_the_field(field: str, value: object) -> None:
    data = {"t_s": 1.0, "frame_id": "map", "nodes": [[0.0, 0.0]], "edges": [], "attention": []}
    data[field] = value
    with pytest.raises(schemas.CodecError, match=f"PerceptualGraph.{field}"):
        schemas.decode("PerceptualGraph", data)
