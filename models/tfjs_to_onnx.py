"""Convert a TFJS graph model (model.json + weight shards) to ONNX.

Why a custom loader: the TFJS converter package drags in a large dependency tree,
and the TFJS topology uses TFJS-only fused ops. Here we rebuild a plain TF GraphDef
(weights inlined as Const values, fused ops split into standard TF ops) and hand it
to tf2onnx.
"""

import argparse
import base64
import json
import os
import sys

import numpy as np

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

import tensorflow as tf  # noqa: E402
import tf2onnx  # noqa: E402
from google.protobuf import json_format  # noqa: E402

DTYPES = {"float32": np.float32, "int32": np.int32, "bool": np.bool_}
NEW_INPUT = "images"
QUANT = {"float16": np.float16, "uint8": np.uint8, "uint16": np.uint16}


def read_weights(manifest, model_dir):
    """Decode every weight of the manifest into numpy arrays by name."""
    out = {}
    for group in manifest:
        blob = b"".join(open(os.path.join(model_dir, p), "rb").read() for p in group["paths"])
        off = 0
        for w in group["weights"]:
            shape = [int(d) for d in w["shape"]]
            count = int(np.prod(shape)) if shape else 1
            q = w.get("quantization")
            stored = QUANT[q["dtype"]] if q else DTYPES[w["dtype"]]
            size = count * np.dtype(stored).itemsize
            raw = np.frombuffer(blob[off : off + size], dtype=stored)
            off += size
            if q and q["dtype"] == "float16":
                arr = raw.astype(np.float32)
            elif q:
                # Affine uint quantization: value = q * scale + min.
                arr = raw.astype(np.float32) * q["scale"] + q["min"]
            else:
                arr = raw.copy()
            out[w["name"]] = arr.astype(DTYPES[w["dtype"]]).reshape(shape)
        if off != len(blob):
            sys.exit(f"weight shard size mismatch: used {off} of {len(blob)} bytes")
    return out


def b64(s):
    return base64.b64encode(s.encode()).decode()


def unfuse(node):
    """Split a TFJS fused conv (conv + BiasAdd [+ Relu/Relu6]) into standard TF nodes."""
    attr = node["attr"]
    ops = [base64.b64decode(s).decode() for s in attr["fused_ops"]["list"]["s"]]
    if not ops or ops[0] != "BiasAdd" or len(ops) > 2 or int(attr["num_args"]["i"]) != 1:
        sys.exit(f"unsupported fused op {node['name']}: {ops}")
    conv_op = "Conv2D" if node["op"] == "_FusedConv2D" else "DepthwiseConv2dNative"
    keep = ("strides", "padding", "data_format", "dilations", "explicit_paddings", "T")
    if conv_op == "Conv2D":
        keep += ("use_cudnn_on_gpu",)
    conv_attr = {k: v for k, v in attr.items() if k in keep}
    name = node["name"]
    x, w, b = node["input"]
    t = {"T": attr["T"]}
    nodes = [
        {"name": name + "/conv", "op": conv_op, "input": [x, w], "attr": conv_attr},
        {
            "name": name + ("/bias" if len(ops) == 2 else ""),
            "op": "BiasAdd",
            "input": [name + "/conv", b],
            "attr": {**t, "data_format": attr.get("data_format", {"s": b64("NHWC")})},
        },
    ]
    if len(ops) == 2:
        if ops[1] not in ("Relu", "Relu6"):
            sys.exit(f"unsupported activation in {name}: {ops[1]}")
        nodes.append({"name": name, "op": ops[1], "input": [name + "/bias"], "attr": t})
    return nodes


def scale_input(nodes, name, new_name, factor):
    """Make the graph take inputs scaled by 1/factor: new placeholder, then × factor."""
    for node in nodes:
        if node["op"] == "Placeholder" and node["name"] == name:
            node["name"] = new_name
            dtype = node["attr"]["dtype"]
            nodes.append({"name": new_name + "/scale", "op": "Const", "attr": {"dtype": dtype}})
            nodes.append({"name": name, "op": "Mul", "input": [new_name, new_name + "/scale"], "attr": {"T": dtype}})
            return np.array(factor, dtype=np.float32)
    sys.exit(f"no placeholder {name}")


def build_graph_def(model_json, model_dir, input_factor):
    topo = model_json["modelTopology"]
    weights = read_weights(model_json["weightsManifest"], model_dir)
    nodes = []
    for node in topo["node"]:
        node.pop("device", None)
        if node["op"] in ("_FusedConv2D", "FusedDepthwiseConv2dNative"):
            nodes.extend(unfuse(node))
            continue
        if node["op"] == "TopKV2":
            # TFJS drops this default-valued attr; TF's importer requires it.
            node["attr"].setdefault("index_type", {"type": "DT_INT32"})
        nodes.append(node)
    (old_input,) = model_json["signature"]["inputs"]
    if input_factor != 1.0:
        weights[NEW_INPUT + "/scale"] = scale_input(nodes, old_input, NEW_INPUT, input_factor)
    gd = json_format.ParseDict({"node": nodes, "versions": topo.get("versions", {})}, tf.compat.v1.GraphDef())
    for n in gd.node:
        if n.op == "Const":
            if n.name not in weights:
                sys.exit(f"constant without weight data: {n.name}")
            n.attr["value"].tensor.CopyFrom(tf.make_tensor_proto(weights.pop(n.name)))
    if weights:
        sys.exit(f"weights without a constant: {sorted(weights)[:5]}")
    return gd


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model_json")
    ap.add_argument("out_onnx")
    ap.add_argument("--outputs", required=True, help="comma-separated output tensor names")
    ap.add_argument("--opset", type=int, default=17)
    ap.add_argument(
        "--input-factor",
        type=float,
        default=1.0,
        help="multiply inputs by this inside the graph (255: the model then takes 0..1 pixels)",
    )
    args = ap.parse_args()
    with open(args.model_json) as f:
        model_json = json.load(f)
    gd = build_graph_def(model_json, os.path.dirname(os.path.abspath(args.model_json)), args.input_factor)
    inputs = [NEW_INPUT + ":0"] if args.input_factor != 1.0 else [n + ":0" for n in model_json["signature"]["inputs"]]
    outputs = [o + ":0" for o in args.outputs.split(",")]
    with tf.Graph().as_default():
        tf.compat.v1.import_graph_def(gd, name="")  # fails loudly on a malformed graph
    tf2onnx.convert.from_graph_def(gd, input_names=inputs, output_names=outputs, opset=args.opset, output_path=args.out_onnx)
    print(f"wrote {args.out_onnx}: inputs {inputs} outputs {outputs}")


if __name__ == "__main__":
    main()
