#include "runtime/ops/conv2d.h"

#include <algorithm>
#include <cstdlib>

namespace dpod::vk::ops {
namespace {
struct Push {
  int32_t N, C, H, W, K, OH, OW, sh, sw, ph, pw, dh, dw, groups, has_bias;
};
int pick_ocb(int kg) { return kg >= 16 ? 16 : (kg >= 8 ? 8 : 4); }

bool plain_forced() {
  const char* env = std::getenv("DPOD_CONV");
  return env && std::string(env) == "plain";
}
// DPOD_DEPTHWISE=generic keeps depthwise layers on conv2d.comp / conv2d_sg.comp (for benchmarks and tests).
bool want_depthwise(const Conv2dParams& p) {
  const char* env = std::getenv("DPOD_DEPTHWISE");
  return p.depthwise() && !plain_forced() && !(env && std::string(env) == "generic");
}
uint32_t activation(const Conv2dParams& p) { return p.relu6 ? 2u : (p.relu ? 1u : 0u); }

// The subgroup variant pays off where per-lane loads are the bottleneck (lavapipe); it needs subgroups of one
// fixed size (DeviceInfo::fixed_subgroup_kernels). DPOD_CONV=plain forces the plain shader.
bool want_subgroup(const Device& d, int kg) {
  if (plain_forced()) return false;
  return d.info().fixed_subgroup_kernels() && kg >= 8;
}
}  // namespace

Conv2d::Conv2d(Device& device, const Conv2dParams& p, const std::vector<float>& weight,
               const std::vector<float>& bias)
    : p_(p),
      ocb_(want_depthwise(p) ? 1 : (p.groups > 0 && p.out_channels > 0 ? pick_ocb(p.out_channels / p.groups) : 4)),
      subgroup_(p.groups > 0 && !want_depthwise(p) && want_subgroup(device, p.out_channels / p.groups)),
      depthwise_(want_depthwise(p)),
      has_bias_(!bias.empty()),
      weight_(device, 4),
      bias_(device, std::max<size_t>(bias.size(), 1) * 4) {
  const std::string name = "Conv2d";
  check_conv2d_params(p, name.c_str());
  const int cg = p.in_channels / p.groups, kg = p.out_channels / p.groups;
  const size_t khw = static_cast<size_t>(p.kernel_h) * p.kernel_w;
  const size_t expected = static_cast<size_t>(p.out_channels) * cg * khw;
  check_shape(weight.size() == expected, name,
              "weight has " + std::to_string(weight.size()) + " values, expected " + std::to_string(expected) +
                  " (" + std::to_string(p.out_channels) + "x" + std::to_string(cg) + "x" +
                  std::to_string(p.kernel_h) + "x" + std::to_string(p.kernel_w) + ")");
  check_shape(bias.empty() || bias.size() == static_cast<size_t>(p.out_channels), name,
              "bias has " + std::to_string(bias.size()) + " values, expected " + std::to_string(p.out_channels));
  if (subgroup_) {
    // One subgroup per workgroup: small feature maps (7x7 in ResNet's last stage) then waste no lanes.
    local_ = device.info().subgroup_size;
    // Blocking measured with `dpod bench ops` on lavapipe: 1x1 convolutions are load-bound and want more
    // pixels per invocation; 3x3 ones reuse each input row segment over 3 taps and prefer 4.
    ocb_ = p.out_channels / p.groups >= 32 ? 32 : 16;
    pxb_ = (p.kernel_h == 1 && p.kernel_w == 1) ? 8 : 4;
    // Tuning knobs for such measurements on other devices.
    if (const char* e = std::getenv("DPOD_PXB")) pxb_ = std::max(1, std::atoi(e));
    if (const char* e = std::getenv("DPOD_OCB")) ocb_ = std::max(16, std::atoi(e) / 16 * 16);
  }
  const int sgs = static_cast<int>(device.info().subgroup_size);
  wvec_ = subgroup_ && ocb_ % (4 * sgs) == 0 && !std::getenv("DPOD_NO_WVEC");
  // Vector input loads need every row and plane 16-byte aligned and whole vec4s per invocation.
  xvec_ = subgroup_ && p.kernel_h == 1 && p.kernel_w == 1 && p.stride_w == 1 && p.pad_left == 0 &&
          p.pad_right == 0 && pxb_ % 4 == 0 && !std::getenv("DPOD_NO_XVEC");
  // Pack OIHW into [group][oc_block][ic][ky][kx][ocb] with zeros past the group's last channel.
  const int nblocks = (kg + ocb_ - 1) / ocb_;
  std::vector<float> packed(static_cast<size_t>(p.groups) * nblocks * cg * khw * ocb_, 0.0f);
  for (int g = 0; g < p.groups; ++g)
    for (int kl = 0; kl < kg; ++kl) {
      const int blk = kl / ocb_, lane = kl % ocb_, k = g * kg + kl;
      for (int ic = 0; ic < cg; ++ic)
        for (size_t s = 0; s < khw; ++s) {
          size_t dst = ((((static_cast<size_t>(g) * nblocks + blk) * cg + ic) * khw + s) * ocb_) + lane;
          packed[dst] = weight[(static_cast<size_t>(k) * cg + ic) * khw + s];
        }
    }
  weight_ = Buffer(device, packed.size() * 4);
  weight_.write(packed.data(), packed.size() * 4);
  if (has_bias_) bias_.write(bias.data(), bias.size() * 4);
  auto u = [](int v) { return static_cast<uint32_t>(v); };
  if (subgroup_) {
    auto make = [&](bool xvec) {
      return &device.pipeline("conv2d_sg.comp", 4, sizeof(Push),
                              {local_, 1, 1, u(ocb_), u(pxb_), u(p.kernel_h), u(p.kernel_w), activation(p),
                               u(p.stride_w), u(p.dilation_w), device.info().subgroup_size, wvec_ ? 1u : 0u,
                               xvec ? 1u : 0u});
    };
    pipeline_ = make(false);
    if (xvec_) pipeline_xvec_ = make(true);
  } else if (depthwise_) {
    // 8 outputs per invocation: measured with `dpod bench ops --only depthwise` on lavapipe (DPOD_PXB tunes).
    pxb_ = 8;
    if (const char* e = std::getenv("DPOD_PXB")) pxb_ = std::clamp(std::atoi(e), 1, 32);
    pipeline_ = nullptr;  // chosen per input shape in record (its workgroup is shaped to the map)
  } else {
    pipeline_ = &device.pipeline("conv2d.comp", 4, sizeof(Push),
                                 {64, 1, 1, u(ocb_), u(pxb_), u(p.kernel_h), u(p.kernel_w), activation(p)});
  }
}

Conv2d::Conv2d(Device& device, const Conv2dParams& p, bool has_bias)
    : Conv2d(device, p,
             std::vector<float>(static_cast<size_t>(std::max(p.out_channels, 0)) *
                                    (p.groups > 0 ? std::max(p.in_channels, 0) / p.groups : 0) *
                                    std::max(p.kernel_h, 0) * std::max(p.kernel_w, 0),
                                0.0f),
             std::vector<float>(has_bias ? std::max(p.out_channels, 0) : 0, 0.0f)) {
  pack_ = &device.pipeline("conv2d_pack.comp", 2, 7 * 4, {64, 1, 1});
}

void Conv2d::record_pack(Sequence& seq, const Tensor& w, const Tensor* bias, bool transpose_flip) const {
  if (!pack_) throw Error("Conv2d::record_pack: this layer was built with fixed weights");
  const int cg = p_.in_channels / p_.groups, kg = p_.out_channels / p_.groups;
  const int khw = p_.kernel_h * p_.kernel_w;
  check_shape(w.numel() == static_cast<int64_t>(p_.out_channels) * cg * khw, "Conv2d",
              "weight tensor " + w.shape().str() + " does not fit the layer");
  check_shape(!transpose_flip || p_.groups == 1, "Conv2d", "transposed packing needs one group");
  const int nblocks = (kg + ocb_ - 1) / ocb_;
  const int32_t total = to_i32(static_cast<int64_t>(p_.groups) * nblocks * cg * khw * ocb_, "packed weights");
  int32_t push[7] = {total, cg, kg, khw, ocb_, nblocks, transpose_flip ? 1 : 0};
  seq.dispatch_linear(*pack_, {&w.buffer(), &weight_}, push, sizeof(push), total);
  if (bias) {
    check_shape(has_bias_ && bias->numel() == p_.out_channels, "Conv2d", "bias tensor does not fit the layer");
    seq.copy(bias->buffer(), bias_, static_cast<uint64_t>(p_.out_channels) * 4);
  }
}

void check_conv2d_params(const Conv2dParams& p, const char* name) {
  check_shape(p.in_channels > 0 && p.out_channels > 0 && p.groups > 0, name, "channels and groups must be > 0");
  check_shape(p.in_channels % p.groups == 0 && p.out_channels % p.groups == 0, name,
              "channels " + std::to_string(p.in_channels) + "->" + std::to_string(p.out_channels) +
                  " are not divisible by groups " + std::to_string(p.groups));
  check_shape(p.kernel_h > 0 && p.kernel_w > 0 && p.stride_h > 0 && p.stride_w > 0 && p.dilation_h > 0 &&
                  p.dilation_w > 0,
              name, "kernel, stride and dilation must be > 0");
  check_shape(p.pad_top >= 0 && p.pad_left >= 0 && p.pad_bottom >= 0 && p.pad_right >= 0, name,
              "negative padding");
}

Shape conv2d_output_shape(const Conv2dParams& p, const Shape& in, const char* layer) {
  check_shape(in.rank() == 4, layer, "input must be NCHW, got " + in.str());
  check_shape(in.c() == p.in_channels, layer,
              "input " + in.str() + " has " + std::to_string(in.c()) + " channels, the layer expects " +
                  std::to_string(p.in_channels));
  const int64_t eh = static_cast<int64_t>(p.dilation_h) * (p.kernel_h - 1) + 1;
  const int64_t ew = static_cast<int64_t>(p.dilation_w) * (p.kernel_w - 1) + 1;
  const int64_t oh = (in.h() + p.pad_top + p.pad_bottom - eh) / p.stride_h + 1;
  const int64_t ow = (in.w() + p.pad_left + p.pad_right - ew) / p.stride_w + 1;
  check_shape(oh > 0 && ow > 0, layer, "input " + in.str() + " is smaller than the kernel");
  return Shape{in.n(), p.out_channels, oh, ow};
}

Shape Conv2d::output_shape(const Shape& in) const { return conv2d_output_shape(p_, in, "Conv2d"); }

double Conv2d::flops(const Shape& in) const {
  Shape o = output_shape(in);
  return 2.0 * o.numel() * (p_.in_channels / p_.groups) * p_.kernel_h * p_.kernel_w;
}

void Conv2d::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  Shape o = output_shape(in.shape());
  check_output(out, o, "Conv2d");
  const int kg = p_.out_channels / p_.groups;
  Push push{to_i32(in.shape().n(), "N"), to_i32(in.shape().c(), "C"), to_i32(in.shape().h(), "H"),
            to_i32(in.shape().w(), "W"), p_.out_channels, to_i32(o.h(), "OH"), to_i32(o.w(), "OW"),
            p_.stride_h, p_.stride_w, p_.pad_top, p_.pad_left, p_.dilation_h, p_.dilation_w, p_.groups,
            has_bias_ ? 1 : 0};
  const int64_t pixels = o.h() * ((o.w() + pxb_ - 1) / pxb_);
  if (depthwise_) {
    const auto [lx, ly] = map_workgroup(pixels);
    auto u = [](int v) { return static_cast<uint32_t>(v); };
    const ComputePipeline& pl = in.device().pipeline(
        "depthwise_conv.comp", 4, sizeof(Push),
        {lx, ly, 1, u(pxb_), u(p_.kernel_h), u(p_.kernel_w), activation(p_), u(p_.stride_w), u(p_.dilation_w)});
    seq.dispatch(pl, {&in.buffer(), &weight_, &bias_, &out.buffer()}, &push, sizeof(push), groups_for(pixels, lx),
                 groups_for(p_.out_channels, ly), static_cast<uint32_t>(o.n()));
    return;
  }
  const uint32_t gy = static_cast<uint32_t>(p_.groups * ((kg + ocb_ - 1) / ocb_));
  const bool vec_rows = pipeline_xvec_ && in.shape().w() % 4 == 0;
  seq.dispatch(vec_rows ? *pipeline_xvec_ : *pipeline_, {&in.buffer(), &weight_, &bias_, &out.buffer()}, &push,
               sizeof(push),
               groups_for(pixels, local_), gy, static_cast<uint32_t>(o.n()));
}

}  // namespace dpod::vk::ops
