#include "runtime/ops/backward.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "runtime/ops/conv2d_backward.h"
#include "runtime/ops/elementwise.h"
#include "runtime/ops/tensor_ops.h"

namespace dpod::vk::ops {

void record_accumulate(Sequence& seq, const Tensor& src, Tensor& dst, bool accumulate, float alpha) {
  check_output(dst, src.shape(), "Accumulate");
  struct {
    int32_t total, accumulate;
    float alpha;
  } p{to_i32(src.numel(), "Accumulate size"), accumulate ? 1 : 0, alpha};
  const auto& pl = src.device().pipeline("grad_accumulate.comp", 2, sizeof(p), {kLocal1D, 1, 1});
  seq.dispatch_linear(pl, {&src.buffer(), &dst.buffer()}, &p, sizeof(p), vec4_invocations(p.total));
}

ReluBackward::ReluBackward(Device& device)
    : pipeline_(&device.pipeline("relu_grad.comp", 3, 8, {kLocal1D, 1, 1})) {}

void ReluBackward::record(Sequence& seq, const Tensor& y, const Tensor& dy, Tensor& dx,
                          bool accumulate) const {
  check_output(dy, y.shape(), "ReluBackward (dy)");
  check_output(dx, y.shape(), "ReluBackward (dx)");
  int32_t p[2] = {to_i32(y.numel(), "ReluBackward size"), accumulate ? 1 : 0};
  seq.dispatch_linear(*pipeline_, {&y.buffer(), &dy.buffer(), &dx.buffer()}, p, sizeof(p), vec4_invocations(p[0]));
}

ClipBackward::ClipBackward(Device& device, float lo, float hi)
    : lo_(lo), hi_(hi), pipeline_(&device.pipeline("clip_grad.comp", 3, 16, {kLocal1D, 1, 1})) {}

void ClipBackward::record(Sequence& seq, const Tensor& y, const Tensor& dy, Tensor& dx, bool accumulate) const {
  check_output(dy, y.shape(), "ClipBackward (dy)");
  check_output(dx, y.shape(), "ClipBackward (dx)");
  struct {
    int32_t total, accumulate;
    float lo, hi;
  } push{to_i32(y.numel(), "ClipBackward size"), accumulate ? 1 : 0, lo_, hi_};
  seq.dispatch_linear(*pipeline_, {&y.buffer(), &dy.buffer(), &dx.buffer()}, &push, sizeof(push),
                      vec4_invocations(push.total));
}

namespace {
struct ReducePush {
  int32_t total, rank, count, accumulate;
  int32_t odims[6], sdims[6], ostride[6];
};
}  // namespace

AddBackward::AddBackward(Device& device)
    : reduce_(&device.pipeline("reduce_broadcast.comp", 2, sizeof(ReducePush), {kLocal1D, 1, 1})) {}

void AddBackward::record(Sequence& seq, const Tensor& dy, Tensor* da, Tensor* db, bool accumulate) const {
  if (da) record_one(seq, dy, *da, accumulate);
  if (db) record_one(seq, dy, *db, accumulate);
}

void AddBackward::record_one(Sequence& seq, const Tensor& dy, Tensor& dx, bool accumulate) const {
  const Shape& o = dy.shape();
  const Shape& s = dx.shape();
  check_shape(Add::output_shape(o, s) == o, "AddBackward",
              "input " + s.str() + " does not broadcast to the output " + o.str());
  if (s.numel() == o.numel()) {  // no broadcasting: the identity
    record_accumulate(seq, dy, dx, accumulate);
    return;
  }
  ReducePush p{};
  p.rank = static_cast<int32_t>(o.rank());
  p.total = to_i32(s.numel(), "AddBackward size");
  p.count = to_i32(o.numel() / std::max<int64_t>(s.numel(), 1), "AddBackward broadcast");
  p.accumulate = accumulate ? 1 : 0;
  int64_t stride = 1;
  for (int i = p.rank - 1; i >= 0; --i) {
    int j = i - static_cast<int>(o.rank() - s.rank());
    p.odims[i] = to_i32(o.dims[i], "dim");
    p.sdims[i] = j >= 0 ? to_i32(s.dims[j], "dim") : 1;
    p.ostride[i] = to_i32(stride, "stride");
    stride *= o.dims[i];
  }
  to_i32(o.numel(), "AddBackward size");
  seq.dispatch(*reduce_, {&dy.buffer(), &dx.buffer()}, &p, sizeof(p), groups_for(p.total));
}

GlobalAvgPoolBackward::GlobalAvgPoolBackward(Device& device)
    : pipeline_(&device.pipeline("global_avgpool_grad.comp", 2, 12, {kLocal1D, 1, 1})) {}

void GlobalAvgPoolBackward::record(Sequence& seq, const Tensor& dy, Tensor& dx, bool accumulate) const {
  check_output(dy, GlobalAvgPool::output_shape(dx.shape()), "GlobalAvgPoolBackward (dy)");
  const int64_t nc = dx.shape().dims[0] * dx.shape().dims[1];
  int32_t p[3] = {to_i32(nc, "NC"), to_i32(dx.numel() / std::max<int64_t>(nc, 1), "HW"), accumulate ? 1 : 0};
  to_i32(dx.numel(), "GlobalAvgPoolBackward size");
  seq.dispatch(*pipeline_, {&dy.buffer(), &dx.buffer()}, p, sizeof(p), groups_for(p[1]),
               static_cast<uint32_t>(p[0]));
}

namespace {
// The local size and the pooling window as specialization constants (3..10: kh, kw, sh, sw, ph, pw, dh, dw):
// the loops unroll and the backward's divisions by the stride become shifts (a division by a push constant
// is a scalar division per lane on lavapipe).
int extent(int kernel, int dilation) { return (kernel - 1) * dilation + 1; }

std::vector<uint32_t> window_spec(const MaxPoolParams& p) {
  auto u = [](int v) { return static_cast<uint32_t>(v); };
  return {8, 8, 1, u(p.kernel_h), u(p.kernel_w), u(p.stride_h), u(p.stride_w), u(p.pad_top), u(p.pad_left),
          u(p.dilation_h), u(p.dilation_w)};
}
}  // namespace

MaxPool2dTrain::MaxPool2dTrain(Device& device, const MaxPoolParams& p)
    : device_(device),
      p_(p),
      shape_(device, p),
      forward_(&device.pipeline("maxpool_train.comp", 3, sizeof(Push), window_spec(p))) {
  // Classes of outputs whose windows cannot overlap: every RY-th row and RX-th column.
  const int ry = (extent(p.kernel_h, p.dilation_h) + p.stride_h - 1) / p.stride_h,
            rx = (extent(p.kernel_w, p.dilation_w) + p.stride_w - 1) / p.stride_w;
  scatter_classes_ = {ry, rx};
  scatter_ = &device.pipeline("maxpool_scatter.comp", 3, sizeof(ScatterPush),
                              {8, 8, 1, static_cast<uint32_t>(ry), static_cast<uint32_t>(rx)});
}

MaxPool2dTrain::Push MaxPool2dTrain::push(const Shape& in) const {
  Shape o = output_shape(in);
  return Push{to_i32(in.n() * in.c(), "NC"),
              to_i32(in.h(), "H"),
              to_i32(in.w(), "W"),
              to_i32(o.h(), "OH"),
              to_i32(o.w(), "OW")};
}

void MaxPool2dTrain::record_forward(Sequence& seq, const Tensor& x, Tensor& y) {
  Shape o = output_shape(x.shape());
  check_output(y, o, "MaxPool2dTrain");
  const uint64_t bytes = static_cast<uint64_t>(o.numel()) * 4;
  if (!indices_ || indices_->size() < bytes) {
    if (indices_) retired_.push_back(std::move(indices_));
    indices_ = std::make_unique<Buffer>(device_, bytes);
  }
  indexed_input_ = x.shape();
  Push p = push(x.shape());
  seq.dispatch(*forward_, {&x.buffer(), &y.buffer(), indices_.get()}, &p, sizeof(p), groups_for(o.w(), 8),
               groups_for(o.h(), 8), static_cast<uint32_t>(p.NC));
}

void MaxPool2dTrain::record_backward(Sequence& seq, const Tensor& dy, Tensor& dx, bool accumulate) const {
  check_shape(indices_ != nullptr && indexed_input_ == dx.shape(), "MaxPool2dTrain",
              "backward for input " + dx.shape().str() + " without a recorded forward of that shape");
  Shape o = output_shape(dx.shape());
  check_output(dy, o, "MaxPool2dTrain backward (dy)");
  Push p = push(dx.shape());
  if (!accumulate) seq.fill_zero(dx.buffer());
  const auto [ry, rx] = scatter_classes_;
  for (int cy = 0; cy < ry; ++cy)
    for (int cx = 0; cx < rx; ++cx) {
      ScatterPush sp{p.NC, p.H, p.W, p.OH, p.OW, cy, cx};
      seq.dispatch(*scatter_, {&dy.buffer(), indices_.get(), &dx.buffer()}, &sp, sizeof(sp),
                   groups_for((p.OW + rx - 1) / rx, 8), groups_for((p.OH + ry - 1) / ry, 8),
                   static_cast<uint32_t>(p.NC));
    }
}

namespace {
struct ResizeGradPush {
  int32_t NC, H, W, OH, OW;
  float scale_h, scale_w;
  int32_t accumulate;
};
}  // namespace

ResizeBilinearBackward::ResizeBilinearBackward(Device& device, float sh, float sw)
    : sh_(sh),
      sw_(sw),
      pipeline_(&device.pipeline("resize_bilinear_grad.comp", 2, sizeof(ResizeGradPush), {8, 8, 1})) {
  check_shape(sh > 0 && sw > 0, "ResizeBilinearBackward", "scales must be > 0");
}

void ResizeBilinearBackward::record(Sequence& seq, const Tensor& dy, Tensor& dx, bool accumulate) const {
  const Shape& s = dx.shape();
  check_shape(s.rank() >= 2, "ResizeBilinearBackward", "input needs at least 2 axes, got " + s.str());
  std::vector<int64_t> od = s.dims;
  od[od.size() - 2] = static_cast<int64_t>(std::floor(s.h() * static_cast<double>(sh_)));
  od[od.size() - 1] = static_cast<int64_t>(std::floor(s.w() * static_cast<double>(sw_)));
  check_output(dy, Shape(od), "ResizeBilinearBackward (dy)");
  ResizeGradPush p{to_i32(s.numel() / std::max<int64_t>(s.h() * s.w(), 1), "NC"),
                   to_i32(s.h(), "H"),
                   to_i32(s.w(), "W"),
                   to_i32(od[od.size() - 2], "OH"),
                   to_i32(od.back(), "OW"),
                   sh_,
                   sw_,
                   accumulate ? 1 : 0};
  // At scale 2 each invocation does four cells of a row (shaders/resize_bilinear_grad.comp).
  const int64_t columns = sh_ == 2.0f && sw_ == 2.0f ? (s.w() + 3) / 4 : s.w();
  seq.dispatch(*pipeline_, {&dy.buffer(), &dx.buffer()}, &p, sizeof(p), groups_for(columns, 8),
               groups_for(s.h(), 8), static_cast<uint32_t>(p.NC));
}

ConcatBackward::ConcatBackward(Device& device, int axis)
    : axis_(axis), pipeline_(&device.pipeline("slice_axis.comp", 2, 24, {kLocal1D, 1, 1})) {}

void ConcatBackward::record(Sequence& seq, const Tensor& dy, const std::vector<Tensor*>& dxs,
                            bool accumulate) const {
  record(seq, dy, dxs, std::vector<bool>(dxs.size(), accumulate));
}

void ConcatBackward::record(Sequence& seq, const Tensor& dy, const std::vector<Tensor*>& dxs,
                            const std::vector<bool>& accumulate, const std::vector<bool>* needed) const {
  check_shape(accumulate.size() == dxs.size(), "ConcatBackward", "one accumulate flag per input");
  check_shape(!needed || needed->size() == dxs.size(), "ConcatBackward", "one needed flag per input");
  const int a = normalize_axis(axis_, dy.shape().rank(), "ConcatBackward");
  int64_t offset = 0;
  for (Tensor* dx : dxs) check_shape(dx != nullptr, "ConcatBackward", "null gradient (shape unknown)");
  for (size_t i = 0; i < dxs.size(); ++i) {
    Tensor* dx = dxs[i];
    const Shape& s = dx->shape();
    bool same = s.rank() == dy.shape().rank();
    for (size_t k = 0; same && k < s.rank(); ++k)
      same = static_cast<int>(k) == a || s.dims[k] == dy.shape().dims[k];
    check_shape(
        same && offset + s.dims[a] <= dy.shape().dims[a], "ConcatBackward",
        "input " + s.str() + " is not a slice of " + dy.shape().str() + " along axis " + std::to_string(a));
    AxisSplit sp = split_at(s, a);
    int32_t p[6] = {to_i32(sp.outer, "outer"), to_i32(sp.axis, "axis"),   to_i32(dy.shape().dims[a], "axis"),
                    to_i32(offset, "offset"),  to_i32(sp.inner, "inner"), accumulate[i] ? 1 : 0};
    if (!needed || (*needed)[i])
      seq.dispatch(*pipeline_, {&dy.buffer(), &dx->buffer()}, p, sizeof(p), groups_for(sp.inner),
                   static_cast<uint32_t>(sp.axis), static_cast<uint32_t>(sp.outer));
    offset += sp.axis;
  }
  check_shape(offset == dy.shape().dims[a], "ConcatBackward",
              "inputs cover " + std::to_string(offset) + " of " + std::to_string(dy.shape().dims[a]) +
                  " along the axis");
}

FullyConnectedTrain::FullyConnectedTrain(Device& device, int in, int out)
    : device_(device),
      in_(in),
      out_(out),
      forward_(device, GemmParams{false, true, 1.0f, 1.0f, false}),
      dx_gemm_(device, GemmParams{false, false, 1.0f, 0.0f, false}),
      dw_gemm_(device, GemmParams{true, false, 1.0f, 0.0f, false}) {
  check_shape(in > 0 && out > 0, "FullyConnectedTrain", "features must be > 0");
}

Shape FullyConnectedTrain::output_shape(const Shape& x) const {
  check_shape(x.rank() >= 2 && x.numel() == x.dims[0] * in_, "FullyConnectedTrain",
              "input " + x.str() + " is not N x " + std::to_string(in_));
  return Shape{x.dims[0], out_};
}

void FullyConnectedTrain::record_forward(Sequence& seq, const Tensor& x, const Tensor& w, const Tensor* b,
                                         Tensor& y) const {
  Shape o = output_shape(x.shape());
  check_output(y, o, "FullyConnectedTrain");
  check_shape(w.numel() == static_cast<int64_t>(in_) * out_ && (!b || b->numel() == out_),
              "FullyConnectedTrain",
              "weight must be " + std::to_string(out_) + "x" + std::to_string(in_) + " and bias " +
                  std::to_string(out_));
  Tensor x2 = x.view(Shape{x.shape().dims[0], in_});
  Tensor y2 = y.view(o);
  Tensor w2 = w.view(Shape{out_, in_});
  if (b) {
    Tensor b1 = b->view(Shape{out_});
    forward_.record(seq, x2, w2, &b1, y2);
  } else {
    forward_.record(seq, x2, w2, nullptr, y2);
  }
}

Tensor& FullyConnectedTrain::scratch(const Shape& s, int which) {
  if (!scratch_[which] || scratch_[which]->shape() != s)
    scratch_[which] = std::make_unique<Tensor>(device_, s);
  return *scratch_[which];
}

void FullyConnectedTrain::record_backward(Sequence& seq, const Tensor& x, const Tensor& dy, const Tensor& w,
                                          Tensor* dx, Tensor* dw, Tensor* db, bool accumulate) {
  Shape o = output_shape(x.shape());
  check_output(dy, o, "FullyConnectedTrain backward (dy)");
  const int64_t n = x.shape().dims[0];
  Tensor x2 = x.view(Shape{n, in_});
  Tensor dy2 = dy.view(o);
  Tensor w2 = w.view(Shape{out_, in_});
  if (dx) {
    check_output(*dx, x.shape(), "FullyConnectedTrain backward (dx)");
    Tensor dx2 = dx->view(Shape{n, in_});
    if (accumulate) {
      Tensor& t = scratch(dx2.shape(), 0);
      dx_gemm_.record(seq, dy2, w2, nullptr, t);
      record_accumulate(seq, t, dx2, true);
    } else {
      dx_gemm_.record(seq, dy2, w2, nullptr, dx2);
    }
  }
  if (dw) {
    check_output(*dw, Shape{out_, in_}, "FullyConnectedTrain backward (dw)");
    Tensor dw2 = dw->view(Shape{out_, in_});
    if (accumulate) {
      Tensor& t = scratch(dw2.shape(), 1);
      dw_gemm_.record(seq, dy2, x2, nullptr, t);
      record_accumulate(seq, t, dw2, true);
    } else {
      dw_gemm_.record(seq, dy2, x2, nullptr, dw2);
    }
  }
  if (db) record_channel_sum(seq, dy2, *db, accumulate);
}

}  // namespace dpod::vk::ops
