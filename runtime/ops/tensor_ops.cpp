#include "runtime/ops/tensor_ops.h"

#include <cmath>

namespace dpod::vk::ops {

int normalize_axis(int axis, size_t rank, const char* layer) {
  int r = static_cast<int>(rank);
  int a = axis < 0 ? axis + r : axis;
  check_shape(a >= 0 && a < r, layer, "axis " + std::to_string(axis) + " out of range for rank " + std::to_string(r));
  return a;
}

AxisSplit split_at(const Shape& s, int axis) {
  AxisSplit sp;
  for (int i = 0; i < axis; ++i) sp.outer *= s.dims[i];
  sp.axis = s.dims[axis];
  for (size_t i = axis + 1; i < s.rank(); ++i) sp.inner *= s.dims[i];
  return sp;
}

namespace {
struct ResizePush {
  int32_t NC, H, W, OH, OW;
  float sh, sw;
};
}  // namespace

ResizeBilinear::ResizeBilinear(Device& device, float sh, float sw)
    : sh_(sh), sw_(sw), pipeline_(&device.pipeline("resize_bilinear.comp", 2, sizeof(ResizePush), {8, 8, 1})) {
  check_shape(sh > 0 && sw > 0 && std::isfinite(sh) && std::isfinite(sw), "ResizeBilinear", "scales must be > 0");
}

Shape ResizeBilinear::output_shape(const Shape& in) const {
  check_shape(in.rank() >= 2, "ResizeBilinear", "input needs at least 2 axes, got " + in.str());
  std::vector<int64_t> d = in.dims;
  d[d.size() - 2] = static_cast<int64_t>(std::floor(in.h() * static_cast<double>(sh_)));
  d[d.size() - 1] = static_cast<int64_t>(std::floor(in.w() * static_cast<double>(sw_)));
  return Shape(d);
}

void ResizeBilinear::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  Shape o = output_shape(in.shape());
  check_output(out, o, "ResizeBilinear");
  const Shape& s = in.shape();
  ResizePush p{to_i32(s.numel() / std::max<int64_t>(s.h() * s.w(), 1), "NC"), to_i32(s.h(), "H"),
               to_i32(s.w(), "W"), to_i32(o.h(), "OH"), to_i32(o.w(), "OW"), sh_, sw_};
  seq.dispatch(*pipeline_, {&in.buffer(), &out.buffer()}, &p, sizeof(p), groups_for(o.w(), 8), groups_for(o.h(), 8),
               static_cast<uint32_t>(p.NC));
}

Concat::Concat(Device& device, int axis)
    : axis_(axis), pipeline_(&device.pipeline("concat.comp", 2, 20, {kLocal1D, 1, 1})) {}

Shape Concat::output_shape(const std::vector<Shape>& in) const {
  check_shape(!in.empty(), "Concat", "no inputs");
  int a = normalize_axis(axis_, in[0].rank(), "Concat");
  std::vector<int64_t> d = in[0].dims;
  for (size_t i = 1; i < in.size(); ++i) {
    bool same = in[i].rank() == in[0].rank();
    for (size_t k = 0; same && k < d.size(); ++k) same = static_cast<int>(k) == a || in[i].dims[k] == d[k];
    check_shape(same, "Concat", "input " + in[i].str() + " does not match " + in[0].str() + " off axis " +
                                    std::to_string(a));
    d[a] += in[i].dims[a];
  }
  return Shape(d);
}

void Concat::record(Sequence& seq, const std::vector<const Tensor*>& in, Tensor& out) const {
  std::vector<Shape> shapes;
  for (auto* t : in) shapes.push_back(t->shape());
  Shape o = output_shape(shapes);
  check_output(out, o, "Concat");
  int a = normalize_axis(axis_, o.rank(), "Concat");
  int64_t offset = 0;
  for (auto* t : in) {
    AxisSplit sp = split_at(t->shape(), a);
    int32_t p[5] = {to_i32(sp.outer, "outer"), to_i32(sp.axis, "axis"), to_i32(o.dims[a], "axis"),
                    to_i32(offset, "offset"), to_i32(sp.inner, "inner")};
    seq.dispatch(*pipeline_, {&t->buffer(), &out.buffer()}, p, sizeof(p), groups_for(sp.inner),
                 static_cast<uint32_t>(sp.axis), static_cast<uint32_t>(sp.outer));
    offset += sp.axis;
  }
}

Softmax::Softmax(Device& device, int axis)
    : axis_(axis), pipeline_(&device.pipeline("softmax.comp", 2, 12, {kLocal1D, 1, 1})) {}

void Softmax::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  check_output(out, in.shape(), "Softmax");
  AxisSplit sp = split_at(in.shape(), normalize_axis(axis_, in.shape().rank(), "Softmax"));
  int32_t p[3] = {to_i32(sp.outer, "outer"), to_i32(sp.axis, "axis"), to_i32(sp.inner, "inner")};
  seq.dispatch_linear(*pipeline_, {&in.buffer(), &out.buffer()}, p, sizeof(p), sp.outer * sp.inner);
}

Argmax::Argmax(Device& device, int axis, bool keepdims, bool select_last)
    : axis_(axis),
      keepdims_(keepdims),
      select_last_(select_last),
      pipeline_(&device.pipeline("argmax.comp", 2, 16, {kLocal1D, 1, 1})) {}

Shape Argmax::output_shape(const Shape& in) const {
  int a = normalize_axis(axis_, in.rank(), "Argmax");
  std::vector<int64_t> d;
  for (size_t i = 0; i < in.rank(); ++i) {
    if (static_cast<int>(i) != a)
      d.push_back(in.dims[i]);
    else if (keepdims_)
      d.push_back(1);
  }
  return Shape(d);
}

void Argmax::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  check_output(out, output_shape(in.shape()), "Argmax");
  AxisSplit sp = split_at(in.shape(), normalize_axis(axis_, in.shape().rank(), "Argmax"));
  int32_t p[4] = {to_i32(sp.outer, "outer"), to_i32(sp.axis, "axis"), to_i32(sp.inner, "inner"),
                  select_last_ ? 1 : 0};
  seq.dispatch_linear(*pipeline_, {&in.buffer(), &out.buffer()}, p, sizeof(p), sp.outer * sp.inner);
}

std::vector<int32_t> Argmax::download_indices(const Tensor& t) {
  std::vector<int32_t> out(static_cast<size_t>(t.numel()));
  t.buffer().read(out.data(), out.size() * 4);
  return out;
}

}  // namespace dpod::vk::ops
