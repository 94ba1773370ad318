"""The TF.js graph-model executor against slow references written with explicit numpy loops.

Each graph is a model.json written here with its weights in a .bin shard; the references follow
TensorFlow's op definitions (NHWC, HWIO filters, 'SAME' = ceil(n / s) outputs with the smaller
half of the padding before), so a layout, padding or channel-order mistake fails.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from holoscene.detect import tfjs

RNG = np.random.default_rng(7)


def b64(s: str) -> str:
    import base64

    return base64.b64encode(s.encode()).decode()


def write_model(folder, nodes, weights, outputs=("out",), quantize=()):
    """model.json + weights.bin in ``folder``; ``weights`` name -> array (float32 or int32)."""
    manifest, blobs = [], []
    for name, arr in weights.items():
        entry = {"name": name, "shape": list(arr.shape), "dtype": "int32" if arr.dtype.kind == "i" else "float32"}
        if name in quantize:
            entry["quantization"] = {"dtype": "float16", "original_dtype": "float32"}
            blobs.append(arr.astype("<f2").tobytes())
        else:
            blobs.append(arr.astype("<i4" if arr.dtype.kind == "i" else "<f4").tobytes())
        manifest.append(entry)
    (folder / "weights.bin").write_bytes(b"".join(blobs))
    const = [{"name": n, "op": "Const", "attr": {}} for n in weights]
    doc = {"format": "graph-model", "modelTopology": {"node": [{"name": "x", "op": "Placeholder"}, *const, *nodes]},
           "weightsManifest": [{"paths": ["weights.bin"], "weights": manifest}],
           "signature": {"outputs": {f"o{i}": {"name": f"{o}:0"} for i, o in enumerate(outputs)}}}
    (folder / "model.json").write_text(json.dumps(doc))
    return tfjs.load_graph(folder / "model.json")


def conv_attr(strides=(1, 1), padding="SAME", fused=None):
    attr = {"strides": {"list": {"i": ["1", str(strides[0]), str(strides[1]), "1"]}},
            "padding": {"s": b64(padding)}, "data_format": {"s": b64("NHWC")},
            "dilations": {"list": {"i": ["1", "1", "1", "1"]}}}
    if fused:
        attr["fused_ops"] = {"list": {"s": [b64(f) for f in fused]}}
    return attr


def naive_conv(x, w, stride, padding, depthwise=False):
    """x (H, W, C), w (kh, kw, C, O or M): TF's definition, one output value at a time."""
    h, wd, c = x.shape
    kh, kw = w.shape[:2]
    if padding == "SAME":
        oh, ow = -(-h // stride[0]), -(-wd // stride[1])
        ph = max((oh - 1) * stride[0] + kh - h, 0) // 2
        pw = max((ow - 1) * stride[1] + kw - wd, 0) // 2
    else:
        oh, ow = (h - kh) // stride[0] + 1, (wd - kw) // stride[1] + 1
        ph = pw = 0
    cout = c * w.shape[3] if depthwise else w.shape[3]
    out = np.zeros((oh, ow, cout))
    for i in range(oh):
        for j in range(ow):
            for o in range(cout):
                acc = 0.0
                for di in range(kh):
                    for dj in range(kw):
                        y, xx = i * stride[0] + di - ph, j * stride[1] + dj - pw
                        if not (0 <= y < h and 0 <= xx < wd):
                            continue
                        if depthwise:
                            ci, m = divmod(o, w.shape[3])
                            acc += x[y, xx, ci] * w[di, dj, ci, m]
                        else:
                            acc += sum(x[y, xx, ci] * w[di, dj, ci, o] for ci in range(c))
                out[i, j, o] = acc
    return out


@pytest.mark.parametrize("size,kernel,stride,padding", [((7, 6), 3, 2, "SAME"), ((8, 8), 3, 2, "SAME"),
                                                        ((5, 9), 4, 2, "SAME"), ((6, 7), 3, 1, "VALID"),
                                                        ((6, 5), 1, 1, "SAME")])
def test_conv2d_matches_the_loop(tmp_path, size, kernel, stride, padding):
    x = RNG.normal(size=(1, *size, 3)).astype(np.float32)
    w = RNG.normal(size=(kernel, kernel, 3, 4)).astype(np.float32)
    g = write_model(tmp_path, [{"name": "out", "op": "Conv2D", "input": ["x", "w"],
                                "attr": conv_attr((stride, stride), padding)}], {"w": w})
    (out,) = tfjs.run_graph(g, {"x": torch.from_numpy(x)}, ["out"])
    ref = naive_conv(x[0].astype(np.float64), w.astype(np.float64), (stride, stride), padding)
    assert out.shape == (1, *ref.shape)
    np.testing.assert_allclose(out[0].numpy(), ref, atol=1e-4)


@pytest.mark.parametrize("stride,mult", [(2, 1), (1, 2), (2, 3)])
def test_fused_depthwise_with_bias_and_relu6_matches_the_loop(tmp_path, stride, mult):
    x = RNG.normal(size=(1, 9, 8, 3)).astype(np.float32) * 3
    w = RNG.normal(size=(3, 3, 3, mult)).astype(np.float32)
    bias = RNG.normal(size=(3 * mult,)).astype(np.float32)
    g = write_model(tmp_path, [{"name": "out", "op": "FusedDepthwiseConv2dNative", "input": ["x", "w", "b"],
                                "attr": conv_attr((stride, stride), "SAME", ["BiasAdd", "Relu6"])}],
                    {"w": w, "b": bias})
    (out,) = tfjs.run_graph(g, {"x": torch.from_numpy(x)}, ["out"])
    ref = np.clip(naive_conv(x[0].astype(np.float64), w.astype(np.float64), (stride, stride), "SAME", True)
                  + bias, 0, 6)
    np.testing.assert_allclose(out[0].numpy(), ref, atol=1e-4)


def test_fused_conv_float16_weights_and_a_chain(tmp_path):
    """_FusedConv2D (BiasAdd, Relu) with float16-stored weights, then Mul/AddV2 by a constant."""
    x = RNG.normal(size=(1, 6, 6, 2)).astype(np.float32)
    w = RNG.normal(size=(3, 3, 2, 3)).astype(np.float32)
    bias = RNG.normal(size=(3,)).astype(np.float32)
    k = np.array([2.0], np.float32)
    nodes = [{"name": "c", "op": "_FusedConv2D", "input": ["x", "w", "b"], "attr": conv_attr((2, 2), "SAME", ["BiasAdd", "Relu"])},
             {"name": "m", "op": "Mul", "input": ["c", "k"]},
             {"name": "out", "op": "AddV2", "input": ["m", "^c", "k"]}]  # a control edge is ignored
    g = write_model(tmp_path, nodes, {"w": w, "b": bias, "k": k}, quantize=("w",))
    (out,) = tfjs.run_graph(g, {"x": torch.from_numpy(x)}, ["out"])
    w16 = w.astype(np.float16).astype(np.float64)
    ref = np.maximum(naive_conv(x[0].astype(np.float64), w16, (2, 2), "SAME") + bias, 0) * 2 + 2
    np.testing.assert_allclose(out[0].numpy(), ref, atol=1e-4)


def naive_resize(x, oh, ow, align_corners, half_pixel):
    """TF's bilinear resize, one output pixel at a time (x: (H, W, C))."""
    h, w = x.shape[:2]

    def src(d, n_out, n_in):
        if align_corners and n_out > 1:
            return d * (n_in - 1) / (n_out - 1)
        s = n_in / n_out
        return (d + 0.5) * s - 0.5 if half_pixel else d * s

    out = np.zeros((oh, ow, x.shape[2]))
    for i in range(oh):
        for j in range(ow):
            y, xx = src(i, oh, h), src(j, ow, w)
            y0, x0 = int(np.floor(y)), int(np.floor(xx))
            fy, fx = y - y0, xx - x0
            c = lambda a, n: min(max(a, 0), n - 1)
            out[i, j] = ((1 - fy) * (1 - fx) * x[c(y0, h), c(x0, w)] + (1 - fy) * fx * x[c(y0, h), c(x0 + 1, w)]
                         + fy * (1 - fx) * x[c(y0 + 1, h), c(x0, w)] + fy * fx * x[c(y0 + 1, h), c(x0 + 1, w)])
    return out


@pytest.mark.parametrize("align_corners,half_pixel", [(False, True), (False, False), (True, False)])
@pytest.mark.parametrize("out_size", [(8, 10), (3, 2)])
def test_resize_bilinear_modes_match_the_loop(tmp_path, align_corners, half_pixel, out_size):
    x = RNG.normal(size=(1, 4, 5, 2)).astype(np.float32)
    g = write_model(tmp_path, [{"name": "out", "op": "ResizeBilinear", "input": ["x", "size"],
                                "attr": {"align_corners": {"b": align_corners}, "half_pixel_centers": {"b": half_pixel}}}],
                    {"size": np.array(out_size, np.int32)})
    (out,) = tfjs.run_graph(g, {"x": torch.from_numpy(x)}, ["out"])
    np.testing.assert_allclose(out[0].numpy(), naive_resize(x[0], *out_size, align_corners, half_pixel), atol=1e-5)


def test_max_pool_same_matches_the_loop(tmp_path):
    x = RNG.normal(size=(1, 6, 7, 2)).astype(np.float32)
    attr = conv_attr((1, 1), "SAME") | {"ksize": {"list": {"i": ["1", "5", "5", "1"]}}}
    g = write_model(tmp_path, [{"name": "out", "op": "MaxPool", "input": ["x"], "attr": attr}], {})
    (out,) = tfjs.run_graph(g, {"x": torch.from_numpy(x)}, ["out"])
    ref = np.array([[[x[0, max(i - 2, 0):i + 3, max(j - 2, 0):j + 3, c].max() for c in range(2)]
                     for j in range(7)] for i in range(6)])
    np.testing.assert_allclose(out[0].numpy(), ref)


def masks(**kw):
    return {k: {"i": str(kw.get(k, 0))} for k in ("begin_mask", "end_mask", "ellipsis_mask", "new_axis_mask",
                                                  "shrink_axis_mask")}


@pytest.mark.parametrize("begin,end,strides,m,ref", [
    ([0, 1], [2, 3], [1, 1], {}, lambda a: a[0:2, 1:3]),
    ([1, 0], [0, 0], [1, 2], {"end_mask": 3}, lambda a: a[1:, ::2]),
    ([0, 2], [0, 3], [1, 1], {"begin_mask": 1, "end_mask": 1, "shrink_axis_mask": 2}, lambda a: a[:, 2]),
    ([0, 0, 0], [0, 0, 0], [1, 1, 1], {"begin_mask": 3, "end_mask": 3, "new_axis_mask": 4}, lambda a: a[:, :, None]),
    ([0, -1], [0, 0], [1, 1], {"ellipsis_mask": 1, "shrink_axis_mask": 2}, lambda a: a[..., -1]),
    ([-2], [0], [1], {"end_mask": 1}, lambda a: a[-2:]),
])
def test_strided_slice_masks_match_numpy(begin, end, strides, m, ref):
    a = np.arange(4 * 5 * 3, dtype=np.float32).reshape(4, 5, 3)
    node = tfjs.GraphNode("s", "StridedSlice", (), masks(**m))
    out = tfjs.OPS["StridedSlice"](node, [torch.from_numpy(a), torch.tensor(begin), torch.tensor(end), torch.tensor(strides)])
    np.testing.assert_array_equal(out.numpy(), ref(a))


def test_index_ops_match_numpy():
    params = torch.arange(24, dtype=torch.float32).reshape(2, 3, 4)
    idx = torch.tensor([[1, 2], [0, 0], [1, 0]], dtype=torch.int32)
    np.testing.assert_array_equal(tfjs.gather_nd(params, idx).numpy(), params.numpy()[[1, 0, 1], [2, 0, 0]])
    gi = torch.tensor([[3, 0], [1, 1]], dtype=torch.int32)
    np.testing.assert_array_equal(tfjs.gather_v2(params, gi, 2).numpy(), np.take(params.numpy(), gi.numpy(), axis=2))
    values, indices = tfjs.top_k(torch.tensor([[0.5, 0.9, 0.5, 0.1, 0.9]]), 4)  # ties: lower index first
    assert indices.tolist() == [[1, 4, 0, 2]] and indices.dtype == torch.int32
    assert values[0].tolist() == pytest.approx([0.9, 0.9, 0.5, 0.5])
    assert tfjs.same_padding(7, 3, 2) == (1, 1) and tfjs.same_padding(8, 3, 2) == (0, 1)


def test_multi_output_references_and_reductions(tmp_path):
    x = RNG.normal(size=(2, 6)).astype(np.float32)
    nodes = [{"name": "top", "op": "TopKV2", "input": ["x", "k"], "attr": {"sorted": {"b": True}}},
             {"name": "parts", "op": "Unpack", "input": ["top:1"], "attr": {"num": {"i": "2"}, "axis": {"i": "0"}}},
             {"name": "fd", "op": "FloorDiv", "input": ["parts:1", "two"]},
             {"name": "mx", "op": "Max", "input": ["x", "ax"], "attr": {"keep_dims": {"b": True}}},
             {"name": "sel", "op": "Select", "input": ["gt", "x", "zero"]},
             {"name": "gt", "op": "Greater", "input": ["x", "zero"]},
             {"name": "am", "op": "ArgMax", "input": ["x", "ax"], "attr": {"output_type": {"type": "DT_INT32"}}}]
    g = write_model(tmp_path, nodes, {"k": np.array(3, np.int32), "two": np.array(2, np.int32),
                                      "ax": np.array([1], np.int32), "zero": np.zeros(1, np.float32)},
                    outputs=("fd", "mx", "sel", "am"))
    fd, mx, sel, am = tfjs.run_graph(g, {"x": torch.from_numpy(x)}, ["fd", "mx", "sel", "am"])
    order = np.argsort(-x, axis=1, kind="stable")[:, :3]
    np.testing.assert_array_equal(fd.numpy(), order[1] // 2)
    np.testing.assert_allclose(mx.numpy(), x.max(1, keepdims=True))
    np.testing.assert_allclose(sel.numpy(), np.where(x > 0, x, 0))
    np.testing.assert_array_equal(am.numpy(), x.argmax(1))


def test_unknown_op_and_bad_files_are_clear_errors(tmp_path):
    with pytest.raises(tfjs.GraphModelError, match="'Erf'"):
        write_model(tmp_path, [{"name": "out", "op": "Erf", "input": ["x"]}], {})
    with pytest.raises(tfjs.GraphModelError, match="no entry in weightsManifest"):
        doc = {"format": "graph-model", "modelTopology": {"node": [{"name": "c", "op": "Const"}]}, "weightsManifest": []}
        tfjs.parse_graph(doc, tmp_path)
    with pytest.raises(tfjs.GraphModelError, match="not a TF.js graph model"):
        tfjs.parse_graph({"format": "layers-model"}, tmp_path)
    g = write_model(tmp_path, [{"name": "out", "op": "Sigmoid", "input": ["missing"]}], {})
    with pytest.raises(tfjs.GraphModelError, match="unknown node 'missing'"):
        tfjs.run_graph(g, {"x": torch.zeros(1)}, ["out"])
    g = write_model(tmp_path, [{"name": "out", "op": "Sigmoid", "input": ["x"]}], {})
    with pytest.raises(tfjs.GraphModelError, match="not fed"):
        tfjs.run_graph(g, {}, ["out"])


def test_layout_ops_of_an_onnx_conversion_match_numpy(tmp_path):
    """Transpose, Pad, PadV2, SplitV, LeakyRelu and SparseToDense (NanoDet's graph: an ONNX
    export converted to TF.js) against numpy, in one graph."""
    x = RNG.normal(size=(1, 3, 4, 5)).astype(np.float32)
    nodes = [{"name": "t", "op": "Transpose", "input": ["x", "perm"]},
             {"name": "p", "op": "Pad", "input": ["t", "pads"]},
             {"name": "p2", "op": "PadV2", "input": ["x", "pads2", "fill"]},
             {"name": "sp", "op": "SplitV", "input": ["x", "sizes", "axis"], "attr": {"num_split": {"i": "2"}}},
             {"name": "lr", "op": "LeakyRelu", "input": ["sp:1"], "attr": {"alpha": {"f": 0.1}}},
             {"name": "sd", "op": "SparseToDense", "input": ["where", "shape", "vals", "zero"]}]
    weights = {"perm": np.array([0, 2, 3, 1], np.int32), "pads": np.array([[0, 0], [1, 2], [0, 1], [0, 0]], np.int32),
               "pads2": np.array([[0, 0], [0, 0], [2, 0], [0, 3]], np.int32), "fill": np.array(-1.5, np.float32),
               "sizes": np.array([2, -1], np.int32), "axis": np.array(3, np.int32),
               "where": np.array([[0], [3]], np.int32), "shape": np.array([5], np.int32),
               "vals": np.array([7, 9], np.int32), "zero": np.array(0, np.int32)}
    g = write_model(tmp_path, nodes, weights, outputs=("p", "p2", "sp", "lr", "sd"))
    p, p2, sp0, sp1, lr, sd = tfjs.run_graph(g, {"x": torch.from_numpy(x)}, ["p", "p2", "sp:0", "sp:1", "lr", "sd"])
    t = x.transpose(0, 2, 3, 1)
    np.testing.assert_array_equal(p.numpy(), np.pad(t, [(0, 0), (1, 2), (0, 1), (0, 0)]))
    np.testing.assert_array_equal(p2.numpy(), np.pad(x, [(0, 0), (0, 0), (2, 0), (0, 3)], constant_values=-1.5))
    np.testing.assert_array_equal(sp0.numpy(), x[..., :2])
    np.testing.assert_array_equal(sp1.numpy(), x[..., 2:])
    np.testing.assert_allclose(lr.numpy(), np.where(x[..., 2:] > 0, x[..., 2:], 0.1 * x[..., 2:]), rtol=1e-6)
    assert sd.tolist() == [7, 0, 0, 9, 0]
