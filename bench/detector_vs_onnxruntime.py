#!/usr/bin/env python3
"""gyslam's detector engine against onnxruntime on the same networks, side by side.

The ONNX graphs are built here from gyslam's own resolved architecture
(`gyslam detect info --model M --json --layers`) and the same PyTorch-named weights, BatchNorm
folded as gyslam folds it. Before timing, each graph is checked against the PyTorch fixture
outputs (../shared/fixtures/detector), so both engines run exactly the network PyTorch defines.

Usage: python3 bench/detector_vs_onnxruntime.py [--gyslam target/release/gyslam] [--rounds 3]
Needs: pip install onnx onnxruntime numpy
"""
import argparse
import json
import os
import statistics
import struct
import subprocess
import tempfile
import time

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

FIX = "../shared/fixtures/detector"


def read_safetensors(path):
    b = open(path, "rb").read()
    n = struct.unpack("<Q", b[:8])[0]
    h = json.loads(b[8:8 + n])
    out = {}
    for k, v in h.items():
        if k == "__metadata__":
            continue
        s, e = v["data_offsets"]
        out[k] = np.frombuffer(b[8 + n + s:8 + n + e], dtype=np.float32).reshape(v["shape"])
    return out


class Graph:
    def __init__(self, weights, eps=1e-3):
        self.w, self.eps, self.nodes, self.inits, self.k = weights, eps, [], [], 0

    def name(self, p="t"):
        self.k += 1
        return f"{p}{self.k}"

    def const(self, arr, p="c"):
        n = self.name(p)
        self.inits.append(numpy_helper.from_array(np.asarray(arr), n))
        return n

    def node(self, op, inputs, **attrs):
        out = self.name(op.lower())
        self.nodes.append(helper.make_node(op, inputs, [out], **attrs))
        return out

    def conv(self, x, prefix, k, s, p, g, act=True, bn=True):
        if bn:
            w = self.w[f"{prefix}.conv.weight"]
            gamma, beta, mean, var = (self.w[f"{prefix}.bn.{n}"] for n in ("weight", "bias", "running_mean", "running_var"))
            scale = gamma / np.sqrt(var + self.eps)
            wf, bf = w * scale[:, None, None, None], beta - mean * scale
        else:
            wf, bf = self.w[f"{prefix}.weight"], self.w[f"{prefix}.bias"]
        y = self.node("Conv", [x, self.const(wf.astype(np.float32)), self.const(bf.astype(np.float32))], kernel_shape=[k, k], strides=[s, s], pads=[p, p, p, p], group=g)
        return self.node("Mul", [y, self.node("Sigmoid", [y])]) if act else y

    def ghost(self, x, prefix, c2, k, s, g, act=True):
        c_ = c2 // 2
        y = self.conv(x, f"{prefix}.cv1", k, s, k // 2, g, act)
        z = self.conv(y, f"{prefix}.cv2", 5, 1, 2, c_, act)
        return self.node("Concat", [y, z], axis=1)

    def ghost_bottleneck(self, x, prefix, c2):
        c_ = c2 // 2
        y = self.ghost(x, f"{prefix}.conv.0", c_, 1, 1, 1, True)
        y = self.ghost(y, f"{prefix}.conv.2", c2, 1, 1, 1, False)
        return self.node("Add", [y, x])

    def module(self, x_list, prefix, m, hw):
        x = x_list[0]
        t = m["type"]
        if t == "Conv":
            return self.conv(x, prefix, m["k"], m["s"], m["p"], m["g"], m["act"])
        if t == "GhostConv":
            return self.ghost(x, prefix, m["c2"], m["k"], m["s"], m["g"], m["act"])
        if t in ("C3", "C3Ghost"):
            c_ = int(m["c2"] * m["e"])
            y = self.conv(x, f"{prefix}.cv1", 1, 1, 0, 1)
            for j in range(m["n"]):
                if t == "C3Ghost":
                    y = self.ghost_bottleneck(y, f"{prefix}.m.{j}", c_)
                else:
                    z = self.conv(self.conv(y, f"{prefix}.m.{j}.cv1", 1, 1, 0, 1), f"{prefix}.m.{j}.cv2", 3, 1, 1, m["g"])
                    y = self.node("Add", [z, y]) if m["shortcut"] else z
            return self.conv(self.node("Concat", [y, self.conv(x, f"{prefix}.cv2", 1, 1, 0, 1)], axis=1), f"{prefix}.cv3", 1, 1, 0, 1)
        if t == "Sppf":
            a = self.conv(x, f"{prefix}.cv1", 1, 1, 0, 1)
            pools = [a]
            for _ in range(3):
                pools.append(self.node("MaxPool", [pools[-1]], kernel_shape=[m["k"], m["k"]], strides=[1, 1], pads=[m["k"] // 2] * 4))
            return self.conv(self.node("Concat", pools, axis=1), f"{prefix}.cv2", 1, 1, 0, 1)
        if t == "Se":
            c = m["c"]
            v = self.node("Flatten", [self.node("GlobalAveragePool", [x])], axis=1)
            h = self.node("Relu", [self.node("MatMul", [v, self.const(self.w[f"{prefix}.fc.0.weight"].T.copy())])])
            g = self.node("Sigmoid", [self.node("MatMul", [h, self.const(self.w[f"{prefix}.fc.2.weight"].T.copy())])])
            return self.node("Mul", [x, self.node("Reshape", [g, self.const(np.array([1, c, 1, 1], dtype=np.int64))])])
        if t == "CoordConv":
            H, W = hw
            rows = np.repeat((np.arange(H) / max(H - 1, 1) * 2 - 1)[:, None], W, 1)
            cols = np.repeat((np.arange(W) / max(W - 1, 1) * 2 - 1)[None, :], H, 0)
            coords = self.const(np.stack([rows, cols])[None].astype(np.float32))
            return self.conv(self.node("Concat", [x, coords], axis=1), f"{prefix}.conv", m["k"], m["s"], m["k"] // 2, 1)
        if t == "Carafe":
            s, ku = m["scale"], m["k_up"]
            enc = self.conv(self.conv(x, f"{prefix}.comp", 1, 1, 0, 1, act=False, bn=False), f"{prefix}.enc", m["k_enc"], 1, m["k_enc"] // 2, 1, act=False, bn=False)
            wts = self.node("Softmax", [self.node("DepthToSpace", [enc], blocksize=s, mode="CRD")], axis=1)
            up = self.node("Resize", [x, "", self.const(np.array([1, 1, s, s], dtype=np.float32))], mode="nearest", coordinate_transformation_mode="asymmetric", nearest_mode="floor")
            r = ku // 2
            H, W = hw[0] * s, hw[1] * s
            padded = self.node("Pad", [up, self.const(np.array([0, 0, s * r, s * r, 0, 0, s * r, s * r], dtype=np.int64))])
            acc = None
            for t_ in range(ku * ku):
                dy, dx = t_ // ku - r, t_ % ku - r
                y0, x0 = s * r + s * dy, s * r + s * dx
                sl = self.node("Slice", [padded, self.const(np.array([y0, x0], dtype=np.int64)), self.const(np.array([y0 + H, x0 + W], dtype=np.int64)), self.const(np.array([2, 3], dtype=np.int64))])
                wt = self.node("Slice", [wts, self.const(np.array([t_], dtype=np.int64)), self.const(np.array([t_ + 1], dtype=np.int64)), self.const(np.array([1], dtype=np.int64))])
                term = self.node("Mul", [sl, wt])
                acc = term if acc is None else self.node("Add", [acc, term])
            return acc
        if t == "Upsample":
            return self.node("Resize", [x, "", self.const(np.array([1, 1, m["scale"], m["scale"]], dtype=np.float32))], mode="nearest", coordinate_transformation_mode="asymmetric", nearest_mode="floor")
        if t == "Concat":
            return self.node("Concat", x_list, axis=1)
        raise ValueError(t)


def build(arch, weights, h, w):
    g = Graph(weights)
    shapes, outs = [], []
    x = "images"
    c, hh, ww = 3, h, w
    for layer in arch["layers"]:
        m = layer["module"]
        if m["type"] == "Detect":
            names = []
            na, no = m["na"], m["nc"] + 5
            for k, f in enumerate(layer["from"]):
                y = g.conv(outs[f], f"model.{layer['index']}.m.{k}", 1, 1, 0, 1, act=False, bn=False)
                H, W = shapes[f]
                y = g.node("Reshape", [y, g.const(np.array([1, na, no, H, W], dtype=np.int64))])
                names.append(g.node("Transpose", [y], perm=[0, 1, 3, 4, 2]))
            graph = helper.make_graph(g.nodes, "gyslam", [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, h, w])], [helper.make_tensor_value_info(n, TensorProto.FLOAT, None) for n in names], g.inits)
            model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
            return model
        inputs = [outs[f] for f in layer["from"]] if layer["index"] else [x]
        in_hw = shapes[layer["from"][0]] if layer["index"] else (hh, ww)
        y = g.module(inputs, f"model.{layer['index']}", m, in_hw)
        # Track spatial size.
        t = m["type"]
        if t in ("Conv", "GhostConv", "CoordConv") and m["s"] != 1:
            pad = m.get("p", m["k"] // 2)
            hw = tuple((v + 2 * pad - m["k"]) // m["s"] + 1 for v in in_hw)
        elif t in ("Carafe", "Upsample"):
            hw = (in_hw[0] * 2, in_hw[1] * 2)
        else:
            hw = in_hw
        shapes.append(hw)
        outs.append(y)
    raise ValueError("no Detect layer")


def arch_of(binary, model):
    out = subprocess.run([binary, "detect", "info", "--model", model, "--json", "--layers"], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)["architecture"]


def time_ort(model, h, w, threads, runs):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(model.SerializeToString(), so, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).random((1, 3, h, w), dtype=np.float32)
    for _ in range(2):
        sess.run(None, {"images": x})
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, {"images": x})
        ts.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--out", default="bench/out")
    ap.add_argument("--precisions", default="fp32", help="gyslam precisions to time, comma-separated (fp32,bf16)")
    a = ap.parse_args()
    precisions = a.precisions.split(",")
    os.makedirs(a.out, exist_ok=True)
    report = {"onnxruntime": ort.__version__, "checks": {}, "ms_median": {}}
    for model, wfile, iofile in [("yolov5s", "yolov5s_nc3.safetensors", "yolov5s_nc3_io.safetensors"), ("gy", "gy_nc3.safetensors", "gy_nc3_io.safetensors")]:
        weights = read_safetensors(os.path.join(FIX, wfile))
        io = read_safetensors(os.path.join(FIX, iofile))
        arch = arch_of(a.gyslam, model)
        _, _, h, w = io["images"].shape
        check = build(arch, weights, h, w)
        sess = ort.InferenceSession(check.SerializeToString(), providers=["CPUExecutionProvider"])
        got = sess.run(None, {"images": io["images"]})
        rel = max(float(np.abs(g - io[k]).max() / np.abs(io[k]).max()) for g, k in zip(got, ["p3", "p4", "p5"]))
        assert rel < 1e-3, f"{model}: the ONNX graph differs from PyTorch ({rel})"
        report["checks"][model] = rel
        for (h, w) in [(640, 640), (256, 320)]:
            graph = build(arch, weights, h, w)
            for threads in (1, 2):
                ort_ms, ours_ms = [], {p: [] for p in precisions}
                for _ in range(a.rounds):
                    ort_ms.append(time_ort(graph, h, w, threads, a.runs))
                    for p in precisions:
                        out = subprocess.run([a.gyslam, "bench", "detect", "--model", model, "--imgsz", f"{w}x{h}", "--threads", str(threads), "--runs", str(a.runs), "--precision", p, "--json"], capture_output=True, text=True, check=True)
                        ours_ms[p].append(json.loads(out.stdout)["ms_median"])
                key = f"{model} {w}x{h} {threads} thread(s)"
                report["ms_median"][key] = {"onnxruntime": statistics.median(ort_ms)}
                for p in precisions:
                    report["ms_median"][key]["gyslam" if p == "fp32" else f"gyslam {p}"] = statistics.median(ours_ms[p])
                print(key, report["ms_median"][key], flush=True)
    with open(os.path.join(a.out, "detector_vs_onnxruntime.json"), "w") as f:
        json.dump(report, f, indent=2)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
