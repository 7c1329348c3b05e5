#include "runtime/ops/elementwise.h"

#include <algorithm>

namespace dpod::vk::ops {

Relu::Relu(Device& device) : pipeline_(&device.pipeline("relu.comp", 2, 4, {kLocal1D, 1, 1})) {}

void Relu::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  check_output(out, in.shape(), "Relu");
  int32_t total = to_i32(in.numel(), "Relu size");
  seq.dispatch_linear(*pipeline_, {&in.buffer(), &out.buffer()}, &total, 4, vec4_invocations(total));
}

Clip::Clip(Device& device, float lo, float hi)
    : lo_(lo), hi_(hi), pipeline_(&device.pipeline("clip.comp", 2, 12, {kLocal1D, 1, 1})) {
  check_shape(!(lo > hi), "Clip", "min " + std::to_string(lo) + " is above max " + std::to_string(hi));
}

void Clip::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  check_output(out, in.shape(), "Clip");
  struct {
    int32_t total;
    float lo, hi;
  } push{to_i32(in.numel(), "Clip size"), lo_, hi_};
  seq.dispatch_linear(*pipeline_, {&in.buffer(), &out.buffer()}, &push, sizeof(push),
                      vec4_invocations(push.total));
}

namespace {
struct AddPush {
  int32_t total, rank, relu;
  int32_t dims[6];
  int32_t astride[6];
  int32_t bstride[6];
};
}  // namespace

Add::Add(Device& device, bool relu)
    : relu_(relu),
      pipeline_(&device.pipeline("add.comp", 3, sizeof(AddPush), {kLocal1D, 1, 1})),
      same_shape_(&device.pipeline("add_vec4.comp", 3, 8, {kLocal1D, 1, 1})) {}

Shape Add::output_shape(const Shape& a, const Shape& b) {
  size_t rank = std::max(a.rank(), b.rank());
  check_shape(rank <= 6, "Add", "more than 6 axes");
  std::vector<int64_t> out(rank);
  for (size_t i = 0; i < rank; ++i) {
    int64_t da = i < rank - a.rank() ? 1 : a.dims[i - (rank - a.rank())];
    int64_t db = i < rank - b.rank() ? 1 : b.dims[i - (rank - b.rank())];
    check_shape(da == db || da == 1 || db == 1, "Add",
                "shapes " + a.str() + " and " + b.str() + " do not broadcast");
    out[i] = std::max(da, db);
  }
  return Shape(out);
}

void Add::record(Sequence& seq, const Tensor& a, const Tensor& b, Tensor& out) const {
  Shape o = output_shape(a.shape(), b.shape());
  check_output(out, o, "Add");
  AddPush p{};
  p.total = to_i32(o.numel(), "Add size");
  p.rank = static_cast<int32_t>(std::max<size_t>(o.rank(), 1));
  p.relu = relu_ ? 1 : 0;
  if (o.rank() == 0) {
    p.dims[0] = 1;
  }
  // Strides of a and b over the output's axes; 0 where the input is broadcast.
  auto strides = [&](const Shape& s, int32_t* dst) {
    int64_t stride = 1;
    for (int i = static_cast<int>(o.rank()) - 1; i >= 0; --i) {
      int j = i - static_cast<int>(o.rank() - s.rank());
      int64_t d = j >= 0 ? s.dims[j] : 1;
      dst[i] = d == 1 ? 0 : static_cast<int32_t>(stride);
      stride *= d;
    }
  };
  for (size_t i = 0; i < o.rank(); ++i) p.dims[i] = static_cast<int32_t>(o.dims[i]);
  strides(a.shape(), p.astride);
  strides(b.shape(), p.bstride);
  if (a.numel() == o.numel() && b.numel() == o.numel()) {  // no broadcasting: vec4s, no index arithmetic
    const int32_t push[2] = {p.total, p.relu};
    seq.dispatch_linear(*same_shape_, {&a.buffer(), &b.buffer(), &out.buffer()}, push, sizeof(push),
                        vec4_invocations(p.total));
    return;
  }
  seq.dispatch_linear(*pipeline_, {&a.buffer(), &b.buffer(), &out.buffer()}, &p, sizeof(p), p.total);
}

namespace {
struct BnPush {  // shaders/batchnorm.comp, dispatched (HW, C, N)
  int32_t N, C, HW;
  float eps;
};
}  // namespace

BatchNorm::BatchNorm(Device& device, const std::vector<float>& scale, const std::vector<float>& bias,
                     const std::vector<float>& mean, const std::vector<float>& var, float epsilon)
    : channels_(static_cast<int>(scale.size())),
      epsilon_(epsilon),
      scale_(device, scale.size() * 4),
      bias_(device, bias.size() * 4),
      mean_(device, mean.size() * 4),
      var_(device, var.size() * 4),
      pipeline_(&device.pipeline("batchnorm.comp", 6, sizeof(BnPush), {kLocal1D, 1, 1})) {
  check_shape(!scale.empty() && bias.size() == scale.size() && mean.size() == scale.size() &&
                  var.size() == scale.size(),
              "BatchNorm", "scale, bias, mean and var must have one value per channel");
  scale_.write(scale.data(), scale.size() * 4);
  bias_.write(bias.data(), bias.size() * 4);
  mean_.write(mean.data(), mean.size() * 4);
  var_.write(var.data(), var.size() * 4);
}

void BatchNorm::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  const Shape& s = in.shape();
  check_shape(s.rank() >= 2 && s.dims[1] == channels_, "BatchNorm",
              "input " + s.str() + " does not have " + std::to_string(channels_) + " channels on axis 1");
  check_output(out, s, "BatchNorm");
  int64_t hw = 1;
  for (size_t i = 2; i < s.rank(); ++i) hw *= s.dims[i];
  to_i32(s.numel(), "BatchNorm size");
  BnPush p{to_i32(s.dims[0], "N"), channels_, to_i32(hw, "HW"), epsilon_};
  // Planes of whole vec4s: four floats per invocation (batchnorm.comp's VEC4).
  const bool vec4 = hw % 4 == 0;
  const ComputePipeline& pl =
      vec4 ? in.device().pipeline("batchnorm.comp", 6, sizeof(BnPush), {kLocal1D, 1, 1, 1}) : *pipeline_;
  seq.dispatch(pl, {&in.buffer(), &scale_, &bias_, &mean_, &var_, &out.buffer()}, &p, sizeof(p),
               groups_for(vec4 ? hw / 4 : hw), static_cast<uint32_t>(channels_), static_cast<uint32_t>(p.N));
}

}  // namespace dpod::vk::ops
