#!/usr/bin/env python3
"""Writes the model-contract test fixtures into model/tests/fixtures/.

Each file breaks the hde model contract in one way (names, shapes, element
types, arity, not ONNX, truncated); expected.json holds the stand-in model's
outputs for two constant inputs, computed with numpy, so the Rust test checks
the borrowed-tensor inference path against an independent computation.

    python3 models/standin/make_fixtures.py   (needs numpy and onnx)
"""
import json
import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
OUT = os.path.join(ROOT, "daemon", "tests", "fixtures")


def model(name, in_name="crop", in_shape=("N", 3, 192, 192), in_type=TensorProto.FLOAT,
          out_name="heading", out_dim=2, out_type=TensorProto.FLOAT, extra_input=False):
    nodes = []
    src = in_name
    if in_type != TensorProto.FLOAT:
        nodes.append(helper.make_node("Cast", [src], ["as_float"], to=TensorProto.FLOAT))
        src = "as_float"
    nodes += [
        helper.make_node("GlobalAveragePool", [src], ["gap"]),
        helper.make_node("Flatten", ["gap"], ["flat"], axis=1),
        helper.make_node("Gemm", ["flat", "W", "B"], ["y" if out_type != TensorProto.FLOAT else out_name]),
    ]
    if out_type != TensorProto.FLOAT:
        nodes.append(helper.make_node("Cast", ["y"], [out_name], to=out_type))
    inputs = [helper.make_tensor_value_info(in_name, in_type, list(in_shape))]
    if extra_input:
        inputs.append(helper.make_tensor_value_info("extra", TensorProto.FLOAT, ["N", 1]))
    rng = np.random.default_rng(7)
    init = [
        numpy_helper.from_array(rng.normal(size=(in_shape[1], out_dim)).astype(np.float32), "W"),
        numpy_helper.from_array(np.zeros(out_dim, np.float32), "B"),
    ]
    g = helper.make_graph(nodes, name, inputs, [helper.make_tensor_value_info(out_name, out_type, ["N", out_dim])],
                          initializer=init)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    onnx.save(m, os.path.join(OUT, name + ".onnx"))


def main():
    os.makedirs(OUT, exist_ok=True)
    model("wrong_input_name", in_name="images")
    model("wrong_output_name", out_name="angles")
    model("wrong_input_shape", in_shape=("N", 3, 128, 128))
    model("wrong_output_shape", out_dim=3)
    model("wrong_input_type", in_type=TensorProto.DOUBLE)
    model("wrong_output_type", out_type=TensorProto.INT64)
    model("two_inputs", extra_input=True)
    with open(os.path.join(OUT, "not_onnx.onnx"), "w") as f:
        f.write("this is not a protobuf\n")
    standin = open(os.path.join(ROOT, "models", "heading-standin.onnx"), "rb").read()
    with open(os.path.join(OUT, "truncated.onnx"), "wb") as f:
        f.write(standin[: len(standin) // 2])

    # Expected stand-in outputs for constant inputs (pooling a constant is
    # the constant, so the output is W^T·c + B).
    m = onnx.load(os.path.join(ROOT, "models", "heading-standin.onnx"))
    w = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    expected = {}
    for c in (0.0, 0.5, -0.25):
        feat = np.full(w["W"].shape[0], c, np.float64)
        expected[str(c)] = (feat @ w["W"].astype(np.float64) + w["B"]).tolist()
    with open(os.path.join(OUT, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)
    print("fixtures written to", OUT)


if __name__ == "__main__":
    main()
