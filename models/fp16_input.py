"""Give an ONNX model a float16 input (a Cast to float32 in front of the graph), for
testing halo's `detector.fp16` input path. usage: fp16_input.py IN.onnx OUT.onnx"""

import sys

import onnx
from onnx import TensorProto, helper


def main():
    src, dst = sys.argv[1], sys.argv[2]
    m = onnx.load(src)
    g = m.graph
    inp = g.input[0]
    dims = [d.dim_value if d.HasField("dim_value") else d.dim_param for d in inp.type.tensor_type.shape.dim]
    new_name = inp.name.split(":")[0] + "_fp16"
    g.node.insert(0, helper.make_node("Cast", [new_name], [inp.name], to=TensorProto.FLOAT, name="fp16_input_cast"))
    g.input.remove(inp)
    g.input.insert(0, helper.make_tensor_value_info(new_name, TensorProto.FLOAT16, dims))
    onnx.checker.check_model(m)
    onnx.save(m, dst)
    print(f"wrote {dst}: input {new_name} float16 {dims}")


if __name__ == "__main__":
    main()
