#include "runtime/ops/conv2d_backward.h"

#include <algorithm>
#include <cstdlib>
#include <string>

#include "runtime/ops/backward.h"

namespace dpod::vk::ops {
namespace {
constexpr uint32_t kReduceLocal = 64;  // power of two, at most the shaders' kMaxLocal
}

Conv2dTrain::Conv2dTrain(Device& device, const Conv2dParams& p)
    : p_(p),
      dummy_bias_(device, 4),
      forward_(&device.pipeline("conv2d_train.comp", 4, sizeof(Push), {8, 8, 1})),
      grad_input_(&device.pipeline("conv2d_grad_input.comp", 3, sizeof(Push), {8, 8, 1})),
      grad_weight_(&device.pipeline("conv2d_grad_weight.comp", 3, sizeof(Push), {16, 4, 1})) {
  const std::string name = "Conv2dTrain";
  check_shape(!p.relu && !p.relu6, name,
              "a fused ReLU or ReLU6 is not differentiable here; use relu / clip layers");
  check_conv2d_params(p, name.c_str());
  if (!std::getenv("DPOD_TRAIN_PLAIN")) {
    fast_forward_ = std::make_unique<Conv2d>(device, p, true);
    const int eh = (p.kernel_h - 1) * p.dilation_h, ew = (p.kernel_w - 1) * p.dilation_w;
    if (p.groups == 1 && p.pad_top <= eh && p.pad_bottom <= eh && p.pad_left <= ew && p.pad_right <= ew) {
      Conv2dParams t = p;
      t.in_channels = p.out_channels;
      t.out_channels = p.in_channels;
      t.stride_h = t.stride_w = 1;
      t.pad_top = eh - p.pad_top, t.pad_bottom = eh - p.pad_bottom;
      t.pad_left = ew - p.pad_left, t.pad_right = ew - p.pad_right;
      fast_input_grad_ = std::make_unique<Conv2d>(device, t, false);
      // Strided: dy with zeros inserted first. The transposed convolution does stride^2 times the useful
      // work, but the plain strided shader ran ResNet's downsampling convolutions at 0.3 GFLOP/s against
      // conv2d_sg's 8-15 (dpod bench train, small preset), so it is still several times faster.
      if (p.stride_h > 1 || p.stride_w > 1)
        zero_insert_ = &device.pipeline("zero_insert.comp", 2, sizeof(ZeroInsertPush),
                                        {8, 8, 1, uint32_t(p.stride_h), uint32_t(p.stride_w)});
    }
    // Its pipeline is chosen in record_input_grad, its workgroup shaped to the map.
    depthwise_grad_input_ = p.depthwise();
    // Its shared-memory tree holds KH x KW x 64 partial sums: up to 5x5 kernels (6.4 KB).
    if (p.depthwise() && p.kernel_h * p.kernel_w <= 25) {
      auto dw = [&](uint32_t local) {
        return &device.pipeline("depthwise_grad_weight.comp", 3, sizeof(Push),
                                {local, 1, 1, uint32_t(p.kernel_h), uint32_t(p.kernel_w), uint32_t(p.stride_w),
                                 uint32_t(p.dilation_w), local});
      };
      depthwise_grad_weight_ = dw(64);
      // Small maps (few 4-pixel blocks per channel): a workgroup of 16 (32 for kernels past 4x4), whose tree
      // of KH x KW partial sums costs a quarter (half).
      depthwise_grad_weight_small_ = dw(p.kernel_h * p.kernel_w <= 16 ? 16 : 32);
    }
    const uint32_t sg = device.info().subgroup_size;
    if (p.groups == 1 && device.info().fixed_subgroup_kernels())
      grad_weight_sg_ =
          &device.pipeline("conv2d_grad_weight_sg.comp", 3, sizeof(Push), {sg, 1, 1, 16, 4, sg});
  }
}

Shape Conv2dTrain::output_shape(const Shape& in) const {
  return conv2d_output_shape(p_, in, "Conv2dTrain");
}

Shape Conv2dTrain::weight_shape() const {
  return Shape{p_.out_channels, p_.in_channels / p_.groups, p_.kernel_h, p_.kernel_w};
}

Conv2dTrain::Push Conv2dTrain::push(const Shape& x, int32_t flag) const {
  Shape o = output_shape(x);
  return Push{to_i32(x.n(), "N"),
              to_i32(x.c(), "C"),
              to_i32(x.h(), "H"),
              to_i32(x.w(), "W"),
              p_.out_channels,
              to_i32(o.h(), "OH"),
              to_i32(o.w(), "OW"),
              p_.kernel_h,
              p_.kernel_w,
              p_.stride_h,
              p_.stride_w,
              p_.pad_top,
              p_.pad_left,
              p_.dilation_h,
              p_.dilation_w,
              p_.groups,
              flag};
}

void Conv2dTrain::check_x(const Tensor& x) const {
  to_i32(x.numel(), "Conv2dTrain input size");
  to_i32(output_shape(x.shape()).numel(), "Conv2dTrain output size");
}

void Conv2dTrain::record_forward(Sequence& seq, const Tensor& x, const Tensor& w, const Tensor* bias,
                                 Tensor& y) const {
  check_x(x);
  Shape o = output_shape(x.shape());
  check_output(y, o, "Conv2dTrain");
  check_shape(w.numel() == weight_shape().numel(), "Conv2dTrain",
              "weight " + w.shape().str() + ", expected " + weight_shape().str());
  check_shape(!bias || bias->numel() == p_.out_channels, "Conv2dTrain",
              "bias " + (bias ? bias->shape().str() : std::string()) + ", expected " +
                  std::to_string(p_.out_channels) + " values");
  if (fast_forward_) {
    fast_forward_->record_pack(seq, w, bias);
    fast_forward_->record(seq, x, y);
    return;
  }
  Push ps = push(x.shape(), bias ? 1 : 0);
  const Buffer& b = bias ? bias->buffer() : dummy_bias_;
  seq.dispatch(*forward_, {&x.buffer(), &w.buffer(), &b, &y.buffer()}, &ps, sizeof(ps), groups_for(o.w(), 8),
               groups_for(o.h(), 8), static_cast<uint32_t>(o.n() * o.c()));
}

void Conv2dTrain::record_input_grad(Sequence& seq, const Tensor& dy, const Tensor& w, Tensor& dx,
                                    bool accumulate) const {
  check_x(dx);
  check_output(dy, output_shape(dx.shape()), "Conv2dTrain input grad (dy)");
  check_shape(w.numel() == weight_shape().numel(), "Conv2dTrain",
              "weight " + w.shape().str() + ", expected " + weight_shape().str());
  // The zero insertion dispatches N x K planes on z: past 65535 the plain strided shader takes it.
  const bool fast = fast_input_grad_ && (!zero_insert_ || dx.shape().n() * p_.out_channels <= 65535);
  if (fast) {
    fast_input_grad_->record_pack(seq, w, nullptr, true);
    const Tensor& src = zero_insert_ ? record_zero_insert(seq, dy, dx.shape()) : dy;
    if (!accumulate) {
      fast_input_grad_->record(seq, src, dx);
      return;
    }
    replace_if_other_shape(scratch_, dx.device(), dx.shape());
    fast_input_grad_->record(seq, src, *scratch_);
    record_accumulate(seq, *scratch_, dx, true);
    return;
  }
  Push ps = push(dx.shape(), accumulate ? 1 : 0);
  const Shape& s = dx.shape();
  if (depthwise_grad_input_) {
    const int64_t pixels = s.h() * ((s.w() + 3) / 4);
    const auto [lx, ly] = map_workgroup(pixels);
    auto u = [](int v) { return static_cast<uint32_t>(v); };
    const ComputePipeline& pl =
        dx.device().pipeline("depthwise_grad_input.comp", 3, sizeof(Push),
                             {lx, ly, 1, u(p_.kernel_h), u(p_.kernel_w), u(p_.stride_h), u(p_.stride_w),
                              u(p_.dilation_h), u(p_.dilation_w)});
    seq.dispatch(pl, {&dy.buffer(), &w.buffer(), &dx.buffer()}, &ps, sizeof(ps), groups_for(pixels, lx),
                 groups_for(s.c(), ly), static_cast<uint32_t>(s.n()));
    return;
  }
  // shaders/conv2d_grad_input.comp: blocks of 4 channels (within a group) x 4 pixels of one stride phase.
  constexpr int64_t kChannels = 4, kPixels = 4;
  const int64_t sw = p_.stride_w, cg = p_.in_channels / p_.groups;
  const int64_t gx = sw * ((s.w() + sw * kPixels - 1) / (sw * kPixels));
  const int64_t gz = s.n() * p_.groups * ((cg + kChannels - 1) / kChannels);
  seq.dispatch(*grad_input_, {&dy.buffer(), &w.buffer(), &dx.buffer()}, &ps, sizeof(ps), groups_for(gx, 8),
               groups_for(s.h(), 8), static_cast<uint32_t>(gz));
}

// A scratch tensor of another shape replaces the old one, which stays alive (retired_) as long as this op:
// a sequence recorded before may still read it when it is submitted. A tensor this slot retired at the
// wanted shape comes back rather than a new one, so shapes that alternate (batches of two sizes) hold one
// tensor per slot and shape; sequences that share it run one after another, as with an unchanged shape.
void Conv2dTrain::replace_if_other_shape(std::unique_ptr<Tensor>& t, Device& device,
                                         const Shape& shape) const {
  if (t && t->shape() == shape) return;
  auto same = std::find_if(retired_.begin(), retired_.end(),
                           [&](const Retired& r) { return r.slot == &t && r.tensor->shape() == shape; });
  std::unique_ptr<Tensor> next;
  if (same != retired_.end()) {
    next = std::move(same->tensor);
    retired_.erase(same);
  } else {
    next = std::make_unique<Tensor>(device, shape);
  }
  if (t) retired_.push_back({&t, std::move(t)});
  t = std::move(next);
}

size_t Conv2dTrain::scratch_tensors() const {
  return size_t(scratch_ != nullptr) + size_t(spread_ != nullptr) + retired_.size();
}

// dy (N x K x OH x OW) spread to the stride-1 grid: dy[oy, ox] at (oy * sh, ox * sw), zeros elsewhere, in
// (N, K, H + pt + pb - eh, W + pl + pr - ew), so that the stride-1 transposed convolution (pads e - p) gives
// exactly the input's H x W, the rows the forward's last window did not reach included.
const Tensor& Conv2dTrain::record_zero_insert(Sequence& seq, const Tensor& dy, const Shape& x) const {
  const int64_t eh = int64_t(p_.kernel_h - 1) * p_.dilation_h, ew = int64_t(p_.kernel_w - 1) * p_.dilation_w;
  const Shape up{x.n(), p_.out_channels, x.h() + p_.pad_top + p_.pad_bottom - eh,
                 x.w() + p_.pad_left + p_.pad_right - ew};
  replace_if_other_shape(spread_, dy.device(), up);
  const Shape d = output_shape(x);  // dy's shape (the caller checked its size against it)
  ZeroInsertPush ps{to_i32(d.n() * d.c(), "N x K"), to_i32(d.h(), "OH"), to_i32(d.w(), "OW"),
                    to_i32(up.h(), "spread H"), to_i32(up.w(), "spread W")};
  seq.dispatch(*zero_insert_, {&dy.buffer(), &spread_->buffer()}, &ps, sizeof(ps), groups_for(up.w(), 8),
               groups_for(up.h(), 8), static_cast<uint32_t>(ps.NC));
  return *spread_;
}

void Conv2dTrain::record_weight_grad(Sequence& seq, const Tensor& x, const Tensor& dy, Tensor& dw,
                                     bool accumulate) const {
  check_x(x);
  check_output(dy, output_shape(x.shape()), "Conv2dTrain weight grad (dy)");
  check_output(dw, weight_shape(), "Conv2dTrain weight grad");
  Push ps = push(x.shape(), accumulate ? 1 : 0);
  if (depthwise_grad_weight_) {
    const Shape o = output_shape(x.shape());
    const int64_t blocks = o.n() * o.h() * ((o.w() + 3) / 4);  // the shader's 4-pixel blocks per channel
    const ComputePipeline& pl = blocks < 256 ? *depthwise_grad_weight_small_ : *depthwise_grad_weight_;
    seq.dispatch(pl, {&x.buffer(), &dy.buffer(), &dw.buffer()}, &ps, sizeof(ps), 1,
                 static_cast<uint32_t>(p_.out_channels), 1);
    return;
  }
  if (grad_weight_sg_) {
    const int64_t cols = static_cast<int64_t>(p_.in_channels) * p_.kernel_h * p_.kernel_w;
    seq.dispatch(*grad_weight_sg_, {&x.buffer(), &dy.buffer(), &dw.buffer()}, &ps, sizeof(ps),
                 groups_for((cols + 3) / 4, grad_weight_sg_->local_size[0]), groups_for(p_.out_channels, 16),
                 1);
    return;
  }
  seq.dispatch(*grad_weight_, {&x.buffer(), &dy.buffer(), &dw.buffer()}, &ps, sizeof(ps),
               groups_for(p_.kernel_h * p_.kernel_w, 16), groups_for(p_.in_channels / p_.groups, 4),
               static_cast<uint32_t>(p_.out_channels));
}

void Conv2dTrain::record_bias_grad(Sequence& seq, const Tensor& dy, Tensor& db, bool accumulate) const {
  check_shape(dy.shape().rank() == 4 && dy.shape().c() == p_.out_channels, "Conv2dTrain bias grad",
              "dy " + dy.shape().str() + " does not have " + std::to_string(p_.out_channels) + " channels");
  record_channel_sum(seq, dy, db, accumulate);
}

void record_channel_sum(Sequence& seq, const Tensor& x, Tensor& out, bool accumulate, float alpha) {
  const Shape& s = x.shape();
  check_shape(s.rank() >= 2, "ChannelSum", "input must be N x C x ..., got " + s.str());
  int64_t hw = 1;
  for (size_t i = 2; i < s.rank(); ++i) hw *= s.dims[i];
  check_shape(out.numel() == s.dims[1], "ChannelSum",
              "output " + out.shape().str() + " does not hold " + std::to_string(s.dims[1]) + " channels");
  struct {
    int32_t N, C, HW, accumulate;
    float alpha;
  } p{to_i32(s.dims[0], "N"), to_i32(s.dims[1], "C"), to_i32(hw, "HW"), accumulate ? 1 : 0, alpha};
  to_i32(s.numel(), "ChannelSum size");
  const auto& pl = x.device().pipeline("channel_sum.comp", 2, sizeof(p), {kReduceLocal, 1, 1});
  seq.dispatch(pl, {&x.buffer(), &out.buffer()}, &p, sizeof(p), 1, static_cast<uint32_t>(p.C), 1);
}

}  // namespace dpod::vk::ops
