#include "runtime/ops/pooling.h"

namespace dpod::vk::ops {
namespace {
struct PoolPush {
  int32_t NC, H, W, OH, OW, kh, kw, sh, sw, ph, pw, dh, dw;
};

int64_t pooled_size(int64_t in, int pad0, int pad1, int k, int s, int d, bool ceil_mode) {
  int64_t span = in + pad0 + pad1 - (static_cast<int64_t>(d) * (k - 1) + 1);
  if (span < 0) return 0;
  int64_t out = ceil_mode ? (span + s - 1) / s + 1 : span / s + 1;
  // As PyTorch and ONNX: the last window must start inside the input or the leading padding.
  if (ceil_mode && (out - 1) * s >= in + pad0) --out;
  return out;
}
}  // namespace

MaxPool2d::MaxPool2d(Device& device, const MaxPoolParams& p)
    : p_(p), pipeline_(&device.pipeline("maxpool.comp", 2, sizeof(PoolPush), {8, 8, 1})) {
  check_shape(p.kernel_h > 0 && p.kernel_w > 0 && p.stride_h > 0 && p.stride_w > 0 && p.dilation_h > 0 &&
                  p.dilation_w > 0,
              "MaxPool2d", "kernel, stride and dilation must be > 0");
}

Shape MaxPool2d::output_shape(const Shape& in) const {
  check_shape(in.rank() == 4, "MaxPool2d", "input must be NCHW, got " + in.str());
  int64_t oh = pooled_size(in.h(), p_.pad_top, p_.pad_bottom, p_.kernel_h, p_.stride_h, p_.dilation_h, p_.ceil_mode);
  int64_t ow =
      pooled_size(in.w(), p_.pad_left, p_.pad_right, p_.kernel_w, p_.stride_w, p_.dilation_w, p_.ceil_mode);
  check_shape(oh > 0 && ow > 0, "MaxPool2d", "input " + in.str() + " is smaller than the window");
  return Shape{in.n(), in.c(), oh, ow};
}

void MaxPool2d::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  Shape o = output_shape(in.shape());
  check_output(out, o, "MaxPool2d");
  PoolPush p{to_i32(in.shape().n() * in.shape().c(), "NC"), to_i32(in.shape().h(), "H"),
             to_i32(in.shape().w(), "W"), to_i32(o.h(), "OH"), to_i32(o.w(), "OW"), p_.kernel_h, p_.kernel_w,
             p_.stride_h, p_.stride_w, p_.pad_top, p_.pad_left, p_.dilation_h, p_.dilation_w};
  check_shape(p.NC <= 65535, "MaxPool2d", "N x C = " + std::to_string(p.NC) + " exceeds one dispatch (65535)");
  seq.dispatch(*pipeline_, {&in.buffer(), &out.buffer()}, &p, sizeof(p), groups_for(o.w(), 8), groups_for(o.h(), 8),
               static_cast<uint32_t>(p.NC));
}

AvgPool2d::AvgPool2d(Device& device, const AvgPoolParams& p)
    : p_(p), pipeline_(&device.pipeline("avgpool.comp", 2, 14 * 4, {8, 8, 1})) {
  check_shape(p.pool.dilation_h == 1 && p.pool.dilation_w == 1, "AvgPool2d", "dilation is not supported");
  MaxPool2d check(device, p.pool);  // the same window checks
}

Shape AvgPool2d::output_shape(const Shape& in) const {
  check_shape(in.rank() == 4, "AvgPool2d", "input must be NCHW, got " + in.str());
  const MaxPoolParams& q = p_.pool;
  int64_t oh = pooled_size(in.h(), q.pad_top, q.pad_bottom, q.kernel_h, q.stride_h, 1, q.ceil_mode);
  int64_t ow = pooled_size(in.w(), q.pad_left, q.pad_right, q.kernel_w, q.stride_w, 1, q.ceil_mode);
  check_shape(oh > 0 && ow > 0, "AvgPool2d", "input " + in.str() + " is smaller than the window");
  return Shape{in.n(), in.c(), oh, ow};
}

void AvgPool2d::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  Shape o = output_shape(in.shape());
  check_output(out, o, "AvgPool2d");
  const MaxPoolParams& q = p_.pool;
  int32_t p[14] = {to_i32(in.shape().n() * in.shape().c(), "NC"), to_i32(in.shape().h(), "H"),
                   to_i32(in.shape().w(), "W"), to_i32(o.h(), "OH"), to_i32(o.w(), "OW"), q.kernel_h, q.kernel_w,
                   q.stride_h, q.stride_w, q.pad_top, q.pad_left, q.pad_bottom, q.pad_right,
                   p_.count_include_pad ? 1 : 0};
  check_shape(p[0] <= 65535, "AvgPool2d", "N x C = " + std::to_string(p[0]) + " exceeds one dispatch (65535)");
  seq.dispatch(*pipeline_, {&in.buffer(), &out.buffer()}, p, sizeof(p), groups_for(o.w(), 8), groups_for(o.h(), 8),
               static_cast<uint32_t>(p[0]));
}

GlobalAvgPool::GlobalAvgPool(Device& device)
    : pipeline_(&device.pipeline("global_avgpool.comp", 2, 8, {kLocal1D, 1, 1})) {}

Shape GlobalAvgPool::output_shape(const Shape& in) {
  check_shape(in.rank() >= 3, "GlobalAvgPool", "input must be N x C x spatial..., got " + in.str());
  std::vector<int64_t> d(in.rank(), 1);
  d[0] = in.dims[0];
  d[1] = in.dims[1];
  return Shape(d);
}

void GlobalAvgPool::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  Shape o = output_shape(in.shape());
  check_output(out, o, "GlobalAvgPool");
  int32_t push[2] = {to_i32(o.numel(), "NC"), to_i32(in.numel() / std::max<int64_t>(o.numel(), 1), "HW")};
  seq.dispatch_linear(*pipeline_, {&in.buffer(), &out.buffer()}, push, 8, push[0]);
}

}  // namespace dpod::vk::ops
