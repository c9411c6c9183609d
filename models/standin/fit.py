#!/usr/bin/env python3
"""Fits the stand-in heading model and exports it as ONNX.

The stand-in is a linear regressor on 16x16 average-pooled crops: ONNX graph
AveragePool(12x12, stride 12) -> Flatten -> Gemm -> heading [N, 2]. It honours
the hde model contract so the whole pipeline runs before the trained MobileNet
(hde-train) exists; its accuracy is printed, not hidden.

    cargo run --release -p hde-vision --example dump_crops -- train.bin 1000 120 60 16
    cargo run --release -p hde-vision --example dump_crops -- test.bin 9000 20 60 16
    python3 models/standin/fit.py train.bin test.bin models/heading-standin.onnx

Needs numpy and onnx (pip install numpy onnx).
"""
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

CELLS = 16
KERNEL = 192 // CELLS

NFEAT = 3 * CELLS * CELLS


def load(path):
    raw = np.fromfile(path, dtype="<f4")
    rec = raw.reshape(-1, NFEAT + 3)
    return rec[:, :NFEAT].astype(np.float64), rec[:, NFEAT:NFEAT + 2].astype(np.float64), rec[:, -1]


def metrics(pred, y):
    mse = float(np.mean(np.sum((pred - y) ** 2, axis=1)) / 2)
    d = np.abs(np.angle(np.exp(1j * (np.arctan2(pred[:, 1], pred[:, 0]) - np.arctan2(y[:, 1], y[:, 0])))))
    return mse, float(np.degrees(d.mean())), float((d < np.pi / 8).mean()), float((d < np.pi / 4).mean())


def main():
    train, test, out = sys.argv[1:4]
    x, y, _ = load(train)
    xt, yt, ct = load(test)
    xa = np.hstack([x, np.ones((len(x), 1))])
    lam = 10.0
    w = np.linalg.solve(xa.T @ xa + lam * np.eye(xa.shape[1]), xa.T @ y)
    pred = np.hstack([xt, np.ones((len(xt), 1))]) @ w
    print(f"train samples {len(x)}, test samples {len(xt)}")
    for name, mask in [("all", ct > 0), ("person", ct == 1), ("car", ct == 2)]:
        mse, deg, a8, a4 = metrics(pred[mask], yt[mask])
        print(f"{name:6s}: MSE {mse:.4f}  AngleDiff {deg:.1f} deg  acc<22.5 {a8:.3f}  acc<45 {a4:.3f}")

    weight = numpy_helper.from_array(w[:-1].astype(np.float32), "W")
    bias = numpy_helper.from_array(w[-1].astype(np.float32), "B")
    nodes = [
        helper.make_node("AveragePool", ["crop"], ["pooled"], kernel_shape=[KERNEL, KERNEL], strides=[KERNEL, KERNEL]),
        helper.make_node("Flatten", ["pooled"], ["flat"], axis=1),
        helper.make_node("Gemm", ["flat", "W", "B"], ["heading"]),
    ]
    graph = helper.make_graph(
        nodes,
        "hde_heading_standin",
        [helper.make_tensor_value_info("crop", TensorProto.FLOAT, ["N", 3, 192, 192])],
        [helper.make_tensor_value_info("heading", TensorProto.FLOAT, ["N", 2])],
        initializer=[weight, bias],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="hde-standin")
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
