"""An executor of TensorFlow.js graph models (``model.json`` + ``.bin`` weight shards) on torch.

Written here from the published file format and TensorFlow's op definitions; no TensorFlow or
tfjs code is used. Conventions, stated once:

- Tensors keep TensorFlow's layouts: images are NHWC, conv filters HWIO ``[kh, kw, in, out]``,
  depthwise filters ``[kh, kw, in, multiplier]``; a conv runs as torch's NCHW op on a permuted
  view (channels-last memory, so no copy) and is permuted back.
- ``padding: SAME`` pads ``max((ceil(n / s) - 1) * s + (k - 1) * d + 1 - n, 0)`` pixels per axis,
  the smaller half before and the larger after (TF's rule), explicitly before the torch op.
- dtypes: DT_FLOAT -> float32, DT_INT32 -> int32, DT_INT64 -> int64, DT_BOOL -> bool; index
  arguments are converted to int64 only where torch needs it.
- A node's outputs are ``name`` (= ``name:0``), ``name:1``...; inputs starting with ``^`` are
  control edges and are ignored.

Only the ops of the models this project runs are implemented (see :data:`OPS`); any other op
raises :class:`GraphModelError` naming it, before anything runs.

``model.json``: ``modelTopology.node`` = [{name, op, input, attr}]; ``weightsManifest`` = [{paths,
weights: [{name, shape, dtype, quantization?}]}]. The weights of all groups are the
concatenation of each group's shards, in manifest order; a quantized weight is stored as
``quantization.dtype`` (float16 as IEEE half; uint8 / uint16 as ``q * scale + min``).
"""

from __future__ import annotations

import base64
import json
import logging
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from holoscene.errors import ModelUnavailableError

log = logging.getLogger(__name__)


class GraphModelError(ModelUnavailableError):
    """A graph model file is malformed or needs an op this executor does not implement."""


_TORCH_DTYPES = {"DT_FLOAT": torch.float32, "DT_INT32": torch.int32, "DT_INT64": torch.int64,
                 "DT_BOOL": torch.bool}
_MANIFEST_DTYPES = {"float32": ("<f4", torch.float32), "int32": ("<i4", torch.int32),
                    "bool": ("|b1", torch.bool)}
_QUANTIZED = {"float16": "<f2", "uint8": "|u1", "uint16": "<u2"}


@dataclass(frozen=True)
class GraphNode:
    """One computing node: ``inputs`` are output references (``"name"`` or ``"name:k"``)."""

    name: str
    op: str
    inputs: tuple[str, ...]
    attr: Mapping[str, Any]


@dataclass(frozen=True)
class GraphModel:
    """A parsed graph model.

    Attributes:
        nodes: computing nodes by name (Const and Placeholder nodes excluded).
        constants: Const values by node name.
        placeholders: the input nodes' names.
        outputs: the signature's outputs, ``{key: reference}`` (e.g. ``{"output_0": "Identity"}``).
    """

    nodes: Mapping[str, GraphNode]
    constants: Mapping[str, torch.Tensor]
    placeholders: tuple[str, ...]
    outputs: Mapping[str, str]


# ---------------------------------------------------------------- parsing


def _decode_weights(manifest: list[dict], folder: Path) -> dict[str, torch.Tensor]:
    """Weights by name from the manifest's shards in ``folder``."""
    out: dict[str, torch.Tensor] = {}
    for group in manifest:
        buf = b"".join((folder / p).read_bytes() for p in group["paths"])
        offset = 0
        for w in group["weights"]:
            shape = [int(s) for s in w["shape"]]
            count = math.prod(shape)
            if w["dtype"] not in _MANIFEST_DTYPES:
                raise GraphModelError(f"weight {w['name']}: dtype {w['dtype']!r} not supported")
            np_dtype, torch_dtype = _MANIFEST_DTYPES[w["dtype"]]
            quant = w.get("quantization")
            stored = _QUANTIZED.get(quant["dtype"]) if quant else np_dtype
            if stored is None:
                raise GraphModelError(f"weight {w['name']}: quantization {quant['dtype']!r} not supported")
            nbytes = count * np.dtype(stored).itemsize
            if offset + nbytes > len(buf):
                raise GraphModelError(f"weight {w['name']} runs past the end of {group['paths']} "
                                      f"({offset + nbytes} > {len(buf)} bytes)")
            arr = np.frombuffer(buf, dtype=stored, count=count, offset=offset)
            offset += nbytes
            if quant and quant["dtype"] != "float16":
                arr = arr.astype(np.float32) * float(quant["scale"]) + float(quant["min"])
            out[w["name"]] = torch.from_numpy(np.array(arr.reshape(shape), dtype=np_dtype)).to(torch_dtype)
        if offset != len(buf):
            raise GraphModelError(f"{group['paths']}: {len(buf) - offset} bytes left after the last weight")
    return out


def parse_graph(doc: Mapping[str, Any], folder: Path) -> GraphModel:
    """Parse a ``model.json`` document whose weight shards lie in ``folder``.

    Raises:
        GraphModelError: not a graph model, a Const without weights, or an op not in :data:`OPS`.
    """
    topo = doc.get("modelTopology")
    if doc.get("format") != "graph-model" or not isinstance(topo, dict) or "node" not in topo:
        raise GraphModelError("not a TF.js graph model (format 'graph-model' with modelTopology.node)")
    weights = _decode_weights(doc.get("weightsManifest", []), folder)
    nodes: dict[str, GraphNode] = {}
    constants: dict[str, torch.Tensor] = {}
    placeholders = []
    for raw in topo["node"]:
        name, op = raw["name"], raw["op"]
        if op == "Const":
            if name not in weights:
                raise GraphModelError(f"Const {name} has no entry in weightsManifest")
            constants[name] = weights[name]
        elif op == "Placeholder":
            placeholders.append(name)
        else:
            if op not in OPS:
                raise GraphModelError(f"op {op!r} (node {name}) is not implemented by holoscene.detect.tfjs")
            inputs = tuple(i for i in raw.get("input", []) if not i.startswith("^"))
            nodes[name] = GraphNode(name, op, inputs, raw.get("attr", {}))
    outputs = {k: v["name"].removesuffix(":0") for k, v in doc.get("signature", {}).get("outputs", {}).items()}
    return GraphModel(nodes, constants, tuple(placeholders), outputs)


def load_graph(path: str | Path) -> GraphModel:
    """Parse ``model.json`` at ``path`` (its shards beside it); see :func:`parse_graph`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise GraphModelError(f"cannot read graph model {path}: {exc}") from None
    return parse_graph(doc, path.parent)


def _split_ref(ref: str) -> tuple[str, int]:
    name, _, index = ref.partition(":")
    return name, int(index) if index else 0


def topological_order(graph: GraphModel, targets: Sequence[str]) -> list[str]:
    """Names of the computing nodes ``targets`` need, each after its inputs (iterative DFS).

    Raises:
        GraphModelError: a reference names no node, or the graph has a cycle.
    """
    order: list[str] = []
    state: dict[str, int] = {}  # 1 visiting, 2 done
    for target in targets:
        stack = [(_split_ref(target)[0], False)]
        while stack:
            name, expanded = stack.pop()
            if name in graph.constants or name in graph.placeholders or state.get(name) == 2:
                continue
            if name not in graph.nodes:
                raise GraphModelError(f"reference to unknown node {name!r}")
            if expanded:
                state[name] = 2
                order.append(name)
                continue
            if state.get(name) == 1:
                raise GraphModelError(f"the graph has a cycle through {name}")
            state[name] = 1
            stack.append((name, True))
            stack.extend((_split_ref(i)[0], False) for i in reversed(graph.nodes[name].inputs))
    return order


# ---------------------------------------------------------------- attributes


def _attr(node: GraphNode, key: str, default: Any = None) -> Any:
    """An attribute's Python value: bool, int, float, str, dtype or list of ints / strs."""
    raw = node.attr.get(key)
    if raw is None:
        return default
    if "b" in raw:
        return bool(raw["b"])
    if "i" in raw:
        return int(raw["i"])
    if "f" in raw:
        return float(raw["f"])
    if "s" in raw:
        return base64.b64decode(raw["s"]).decode()
    if "type" in raw:
        if raw["type"] not in _TORCH_DTYPES:
            raise GraphModelError(f"{node.name}: dtype {raw['type']} not supported")
        return _TORCH_DTYPES[raw["type"]]
    if "list" in raw:
        lst = raw["list"]
        if "i" in lst:
            return [int(v) for v in lst["i"]]
        if "s" in lst:
            return [base64.b64decode(v).decode() for v in lst["s"]]
        return []
    return default


def _ints(t: torch.Tensor) -> list[int]:
    return [int(v) for v in t.reshape(-1).tolist()]


# ---------------------------------------------------------------- convolutions


def same_padding(size: int, kernel: int, stride: int, dilation: int = 1) -> tuple[int, int]:
    """TF 'SAME' padding (before, after) of one axis of length ``size``."""
    out = -(-size // stride)
    total = max((out - 1) * stride + (kernel - 1) * dilation + 1 - size, 0)
    return total // 2, total - total // 2


def _pad_nchw(x: torch.Tensor, node: GraphNode, kh: int, kw: int, sh: int, sw: int, dh: int, dw: int,
              value: float = 0.0) -> torch.Tensor:
    padding = _attr(node, "padding", "VALID")
    if padding == "VALID":
        return x
    if padding != "SAME":
        raise GraphModelError(f"{node.name}: padding {padding!r} not supported")
    top, bottom = same_padding(x.shape[2], kh, sh, dh)
    left, right = same_padding(x.shape[3], kw, sw, dw)
    if top == bottom == left == right == 0:
        return x
    return F.pad(x, (left, right, top, bottom), value=value)


def _conv_params(node: GraphNode) -> tuple[int, int, int, int]:
    if _attr(node, "data_format", "NHWC") != "NHWC":
        raise GraphModelError(f"{node.name}: only NHWC is supported")
    strides = _attr(node, "strides", [1, 1, 1, 1])
    dilations = _attr(node, "dilations", [1, 1, 1, 1])
    return strides[1], strides[2], dilations[1], dilations[2]


def conv2d_nhwc(x: torch.Tensor, filt: torch.Tensor, node: GraphNode, depthwise: bool) -> torch.Tensor:
    """Conv2D / DepthwiseConv2dNative: x (N, H, W, C), filt HWIO or (kh, kw, C, M) -> NHWC."""
    sh, sw, dh, dw = _conv_params(node)
    kh, kw, cin, cout = filt.shape
    xc = _pad_nchw(x.permute(0, 3, 1, 2), node, kh, kw, sh, sw, dh, dw)
    if depthwise:
        weight = filt.permute(2, 3, 0, 1).reshape(cin * cout, 1, kh, kw)  # out channel c * M + m
        y = F.conv2d(xc, weight, stride=(sh, sw), dilation=(dh, dw), groups=cin)
    else:
        y = F.conv2d(xc, filt.permute(3, 2, 0, 1), stride=(sh, sw), dilation=(dh, dw))
    return y.permute(0, 2, 3, 1)


_ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "Relu": F.relu, "Relu6": lambda t: t.clamp(0.0, 6.0), "Sigmoid": torch.sigmoid, "Elu": F.elu,
    "Tanh": torch.tanh,
}


def _fused(node: GraphNode, args: list[torch.Tensor], depthwise: bool) -> torch.Tensor:
    y = conv2d_nhwc(args[0], args[1], node, depthwise)
    extra = args[2:]
    for op in _attr(node, "fused_ops", []):
        if op == "BiasAdd":
            if not extra:
                raise GraphModelError(f"{node.name}: BiasAdd without a bias input")
            y = y + extra.pop(0)
        elif op in _ACTIVATIONS:
            y = _ACTIVATIONS[op](y)
        elif op == "LeakyRelu":
            y = F.leaky_relu(y, _attr(node, "leakyrelu_alpha", 0.2))
        else:
            raise GraphModelError(f"{node.name}: fused op {op!r} not implemented")
    return y


def _max_pool(node: GraphNode, x: torch.Tensor) -> torch.Tensor:
    _, kh, kw, _ = _attr(node, "ksize")
    sh, sw, _, _ = _conv_params(node)
    xc = _pad_nchw(x.permute(0, 3, 1, 2), node, kh, kw, sh, sw, 1, 1, value=-math.inf)
    return F.max_pool2d(xc, (kh, kw), (sh, sw)).permute(0, 2, 3, 1)


# ---------------------------------------------------------------- resize


def resize_source(out_size: int, in_size: int, align_corners: bool, half_pixel: bool) -> torch.Tensor:
    """(out_size,) float source coordinates (input pixel indices) of a TF image resize."""
    dst = torch.arange(out_size, dtype=torch.float64)
    if align_corners and out_size > 1:
        return dst * ((in_size - 1) / (out_size - 1))
    scale = in_size / out_size
    return (dst + 0.5) * scale - 0.5 if half_pixel else dst * scale


def resize_bilinear_nhwc(x: torch.Tensor, size: Sequence[int], align_corners: bool, half_pixel: bool) -> torch.Tensor:
    """TF ResizeBilinear: (N, H, W, C) -> (N, size[0], size[1], C); source indices clamped."""
    out = x
    for axis, (n_out, n_in) in ((1, (size[0], x.shape[1])), (2, (size[1], x.shape[2]))):
        src = resize_source(n_out, n_in, align_corners, half_pixel)
        lo = torch.floor(src)
        frac = (src - lo).to(x.dtype)
        i0 = lo.long().clamp(0, n_in - 1)
        i1 = (lo.long() + 1).clamp(0, n_in - 1)
        shape = [1] * x.ndim
        shape[axis] = n_out
        frac = frac.reshape(shape)
        out = out.index_select(axis, i0) * (1 - frac) + out.index_select(axis, i1) * frac
    return out


# ---------------------------------------------------------------- indexing


def strided_slice(x: torch.Tensor, begin: list[int], end: list[int], strides: list[int], masks: dict[str, int]) -> torch.Tensor:
    """TF StridedSlice with its five bit masks (begin, end, ellipsis, new_axis, shrink_axis)."""
    bm, em, elm, nm, sm = (masks[k] for k in ("begin_mask", "end_mask", "ellipsis_mask", "new_axis_mask",
                                             "shrink_axis_mask"))
    n_spec = len(begin)
    real_specs = sum(1 for i in range(n_spec) if not (nm >> i) & 1 and not (elm >> i) & 1)
    index: list[Any] = []
    dim = 0
    for i in range(n_spec):
        if (elm >> i) & 1:
            skip = x.ndim - dim - real_specs
            index.extend([slice(None)] * skip)
            dim += skip
            continue
        if (nm >> i) & 1:
            index.append(None)
            continue
        if (sm >> i) & 1:
            b = begin[i] + x.shape[dim] if begin[i] < 0 else begin[i]
            index.append(b)
        else:
            b = None if (bm >> i) & 1 else begin[i]
            e = None if (em >> i) & 1 else end[i]
            s = strides[i]
            if s < 0:
                raise GraphModelError("StridedSlice with a negative stride is not supported")
            index.append(slice(b, e, s))
        dim += 1
    return x[tuple(index)]


def gather_nd(params: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
    """TF GatherNd: indices (..., M) index the first M dims of params."""
    m = indices.shape[-1]
    idx = indices.long().reshape(-1, m)
    return params[tuple(idx[:, j] for j in range(m))].reshape(*indices.shape[:-1], *params.shape[m:])


def gather_v2(params: torch.Tensor, indices: torch.Tensor, axis: int) -> torch.Tensor:
    """TF GatherV2 (batch_dims 0): result shape params[:axis] + indices + params[axis+1:]."""
    axis = axis % params.ndim
    taken = params.index_select(axis, indices.long().reshape(-1))
    return taken.reshape(*params.shape[:axis], *indices.shape, *params.shape[axis + 1:])


def top_k(x: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """TF TopKV2 along the last axis: values and int32 indices, ties by lower index first."""
    values, indices = torch.sort(x, dim=-1, descending=True, stable=True)
    return values[..., :k], indices[..., :k].to(torch.int32)


def _reduce(fn: Callable, node: GraphNode, x: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
    dims = tuple(a % x.ndim for a in _ints(axes)) if x.ndim else ()
    keep = _attr(node, "keep_dims", False)
    if not dims:
        return x
    return fn(x, dims, keep)


def _select(cond: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    if cond.ndim == 1 and a.ndim > 1:  # Select (v1): a vector condition picks whole rows
        cond = cond.reshape(-1, *([1] * (a.ndim - 1)))
    return torch.where(cond, a, b)


def _floor_div(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    if a.is_floating_point():
        return torch.floor(a / b)
    return torch.div(a, b, rounding_mode="floor")


def _squeeze(node: GraphNode, x: torch.Tensor) -> torch.Tensor:
    dims = _attr(node, "squeeze_dims", [])
    if not dims:
        return x.squeeze()
    for d in sorted((d % x.ndim for d in dims), reverse=True):
        x = x.squeeze(d)
    return x


def _expand_dims(x: torch.Tensor, dim: torch.Tensor) -> torch.Tensor:
    d = int(dim.reshape(-1)[0])
    return x.unsqueeze(d if d >= 0 else d + x.ndim + 1)


def _range(node: GraphNode, start: torch.Tensor, limit: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    dtype = _attr(node, "Tidx", torch.int32)
    return torch.arange(start.item(), limit.item(), delta.item(), dtype=torch.float64).to(dtype)


def _pad(x: torch.Tensor, paddings: torch.Tensor, value: float = 0.0) -> torch.Tensor:
    """TF Pad / PadV2 (constant): ``paddings`` (ndim, 2) = (before, after) per axis, first axis first."""
    pads = torch.as_tensor(paddings).reshape(-1, 2).tolist()
    flat = [int(v) for before_after in reversed(pads) for v in before_after]  # torch: last axis first
    return F.pad(x, flat, value=value)


def _split_v(node: GraphNode, x: torch.Tensor, sizes: torch.Tensor, axis: torch.Tensor) -> list[torch.Tensor]:
    """TF SplitV: pieces of ``sizes`` along ``axis`` (one size may be -1: the rest)."""
    dim = int(axis.reshape(-1)[0]) % x.ndim
    lengths = _ints(sizes)
    if lengths.count(-1) > 1:
        raise GraphModelError(f"{node.name}: SplitV with more than one -1 size")
    if -1 in lengths:
        lengths[lengths.index(-1)] = x.shape[dim] - (sum(lengths) + 1)
    return list(torch.split(x, lengths, dim=dim))


def sparse_to_dense(indices: torch.Tensor, shape: torch.Tensor, values: torch.Tensor,
                    default: torch.Tensor) -> torch.Tensor:
    """TF SparseToDense: a ``shape`` tensor of ``default`` with ``values`` (scalar or (N,)) at the
    (N, rank) (or (N,) for rank 1) ``indices``."""
    dims = _ints(shape)
    out = torch.full(dims, default.item(), dtype=values.dtype)
    idx = indices.long().reshape(-1, max(len(dims), 1))
    vals = values.reshape(-1).expand(len(idx)) if values.numel() == 1 else values.reshape(-1)
    if len(idx):
        out[tuple(idx[:, j] for j in range(idx.shape[1]))] = vals
    return out


def _masks(node: GraphNode) -> dict[str, int]:
    return {k: _attr(node, k, 0) for k in ("begin_mask", "end_mask", "ellipsis_mask", "new_axis_mask",
                                          "shrink_axis_mask")}


Op = Callable[[GraphNode, list[torch.Tensor]], "torch.Tensor | list[torch.Tensor]"]

#: Implemented ops: each takes the node and its input values and returns one value or a list.
OPS: dict[str, Op] = {
    "Identity": lambda n, a: a[0],
    "Cast": lambda n, a: a[0].to(_attr(n, "DstT")),
    "Conv2D": lambda n, a: conv2d_nhwc(a[0], a[1], n, depthwise=False),
    "DepthwiseConv2dNative": lambda n, a: conv2d_nhwc(a[0], a[1], n, depthwise=True),
    "_FusedConv2D": lambda n, a: _fused(n, list(a), depthwise=False),
    "FusedDepthwiseConv2dNative": lambda n, a: _fused(n, list(a), depthwise=True),
    "MaxPool": lambda n, a: _max_pool(n, a[0]),
    "BiasAdd": lambda n, a: a[0] + a[1],
    "Add": lambda n, a: a[0] + a[1],
    "AddV2": lambda n, a: a[0] + a[1],
    "AddN": lambda n, a: torch.stack(torch.broadcast_tensors(*a)).sum(0),
    "Sub": lambda n, a: a[0] - a[1],
    "Mul": lambda n, a: a[0] * a[1],
    "RealDiv": lambda n, a: a[0] / a[1],
    "FloorDiv": lambda n, a: _floor_div(a[0], a[1]),
    "FloorMod": lambda n, a: torch.remainder(a[0], a[1]),
    "Maximum": lambda n, a: torch.maximum(a[0], a[1]),
    "Minimum": lambda n, a: torch.minimum(a[0], a[1]),
    "SquaredDifference": lambda n, a: (a[0] - a[1]) ** 2,
    "Abs": lambda n, a: a[0].abs(),
    "Exp": lambda n, a: a[0].exp(),
    "Sqrt": lambda n, a: a[0].sqrt(),
    "Rsqrt": lambda n, a: a[0].rsqrt(),
    "Square": lambda n, a: a[0] * a[0],
    "Floor": lambda n, a: a[0].floor(),
    "Reciprocal": lambda n, a: 1.0 / a[0],
    "Sigmoid": lambda n, a: torch.sigmoid(a[0]),
    "Relu": lambda n, a: F.relu(a[0]),
    "Relu6": lambda n, a: a[0].clamp(0.0, 6.0),
    "Less": lambda n, a: a[0] < a[1],
    "Greater": lambda n, a: a[0] > a[1],
    "GreaterEqual": lambda n, a: a[0] >= a[1],
    "Equal": lambda n, a: a[0] == a[1],
    "LogicalAnd": lambda n, a: a[0] & a[1],
    "Select": lambda n, a: _select(a[0], a[1], a[2]),
    "Shape": lambda n, a: torch.tensor(list(a[0].shape), dtype=_attr(n, "out_type", torch.int32)),
    "Size": lambda n, a: torch.tensor(a[0].numel(), dtype=_attr(n, "out_type", torch.int32)),
    "Reshape": lambda n, a: a[0].reshape(_ints(a[1])),
    "Squeeze": lambda n, a: _squeeze(n, a[0]),
    "ExpandDims": lambda n, a: _expand_dims(a[0], a[1]),
    "Pack": lambda n, a: torch.stack(list(a), dim=_attr(n, "axis", 0)),
    "Unpack": lambda n, a: list(torch.unbind(a[0], dim=_attr(n, "axis", 0))),
    "ConcatV2": lambda n, a: torch.cat(list(a[:-1]), dim=int(a[-1])),
    "Split": lambda n, a: list(torch.chunk(a[1], _attr(n, "num_split"), dim=int(a[0]))),
    "Tile": lambda n, a: a[0].repeat(_ints(a[1])),
    "Fill": lambda n, a: torch.full(_ints(a[0]), a[1].item(), dtype=a[1].dtype),
    "Range": lambda n, a: _range(n, a[0], a[1], a[2]),
    "StridedSlice": lambda n, a: strided_slice(a[0], _ints(a[1]), _ints(a[2]), _ints(a[3]), _masks(n)),
    "GatherNd": lambda n, a: gather_nd(a[0], a[1]),
    "GatherV2": lambda n, a: gather_v2(a[0], a[1], int(a[2])),
    "TopKV2": lambda n, a: list(top_k(a[0], int(a[1]))),
    "ArgMax": lambda n, a: torch.argmax(a[0], dim=int(a[1])).to(_attr(n, "output_type", torch.int64)),
    "Max": lambda n, a: _reduce(lambda x, d, k: torch.amax(x, d, keepdim=k), n, a[0], a[1]),
    "Min": lambda n, a: _reduce(lambda x, d, k: torch.amin(x, d, keepdim=k), n, a[0], a[1]),
    "Sum": lambda n, a: _reduce(lambda x, d, k: torch.sum(x, d, keepdim=k), n, a[0], a[1]),
    "Mean": lambda n, a: _reduce(lambda x, d, k: torch.mean(x, d, keepdim=k), n, a[0], a[1]),
    "LeakyRelu": lambda n, a: F.leaky_relu(a[0], _attr(n, "alpha", 0.2)),
    "Transpose": lambda n, a: a[0].permute(_ints(a[1])),
    "Pad": lambda n, a: _pad(a[0], a[1]),
    "PadV2": lambda n, a: _pad(a[0], a[1], float(a[2].item())),
    "SplitV": lambda n, a: _split_v(n, a[0], a[1], a[2]),
    "SparseToDense": lambda n, a: sparse_to_dense(a[0], a[1], a[2], a[3]),
    "ResizeBilinear": lambda n, a: resize_bilinear_nhwc(a[0], _ints(a[1]), _attr(n, "align_corners", False),
                                                        _attr(n, "half_pixel_centers", False)),
}


# ---------------------------------------------------------------- running


def run_graph(graph: GraphModel, feeds: Mapping[str, torch.Tensor], targets: Sequence[str]) -> list[torch.Tensor]:
    """Evaluate ``targets`` (output references) given ``feeds`` (placeholder name -> tensor).

    Values no later node needs are dropped as the run goes. Runs under ``torch.no_grad``.

    Raises:
        GraphModelError: a placeholder is not fed, or an op fails (the message names the node).
    """
    missing = [p for p in graph.placeholders if p not in feeds]
    order = topological_order(graph, targets)
    needed = {_split_ref(i)[0] for name in order for i in graph.nodes[name].inputs}
    if any(p in needed or p in {_split_ref(t)[0] for t in targets} for p in missing):
        raise GraphModelError(f"placeholders not fed: {missing}")
    last_use: dict[str, int] = {}
    for step, name in enumerate(order):
        for ref in graph.nodes[name].inputs:
            last_use[_split_ref(ref)[0]] = step
    keep = {_split_ref(t)[0] for t in targets}
    values: dict[str, list[torch.Tensor]] = {k: [v] for k, v in feeds.items()}
    with torch.no_grad():
        for step, name in enumerate(order):
            node = graph.nodes[name]
            args = [_value(graph, values, ref) for ref in node.inputs]
            try:
                out = OPS[node.op](node, args)
            except GraphModelError:
                raise
            except (RuntimeError, ValueError, IndexError, TypeError) as exc:
                shapes = [tuple(a.shape) for a in args]
                raise GraphModelError(f"{node.op} node {name} failed on inputs {shapes}: {exc}") from exc
            values[name] = out if isinstance(out, list) else [out]
            for ref in node.inputs:
                src = _split_ref(ref)[0]
                if last_use.get(src) == step and src not in keep and src in graph.nodes:
                    values.pop(src, None)
    return [_value(graph, values, t) for t in targets]


def _value(graph: GraphModel, values: dict[str, list[torch.Tensor]], ref: str) -> torch.Tensor:
    name, index = _split_ref(ref)
    if name in graph.constants:
        return graph.constants[name]
    return values[name][index]


class TfjsModel:
    """A loaded graph model with a lock (one run at a time) and a torch thread count: a run sets
    torch's process-wide intra-op thread count to it and restores the previous one after.

    Attributes:
        name: the model's file name. graph: the parsed :class:`GraphModel`.
    """

    def __init__(self, path: Path, num_threads: int) -> None:
        self.name = Path(path).name
        self.graph = load_graph(path)
        self._num_threads = num_threads
        self._lock = threading.Lock()

    def run(self, feeds: Mapping[str, torch.Tensor], targets: Sequence[str] | None = None) -> list[torch.Tensor]:
        """Evaluate ``targets`` (default: the signature's outputs in key order)."""
        targets = list(targets) if targets is not None else [self.graph.outputs[k] for k in sorted(self.graph.outputs)]
        with self._lock:
            before = torch.get_num_threads()
            torch.set_num_threads(self._num_threads)
            try:
                return run_graph(self.graph, feeds, targets)
            finally:
                torch.set_num_threads(before)
