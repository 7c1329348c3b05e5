#include "runtime/ops/batchnorm_train.h"

#include <string>

namespace dpod::vk::ops {
namespace {
constexpr uint32_t kReduceLocal = 64;  // power of two, at most the shaders' kMaxLocal

struct StatsPush {
  int32_t N, C, HW, update_running;
  float momentum;
};
struct NormPush {  // as BatchNorm's (shaders/batchnorm.comp), dispatched (HW, C, N)
  int32_t N, C, HW;
  float eps;
};
struct GradPush {
  int32_t N, C, HW, accumulate;
  float eps;
};

int64_t spatial(const Shape& s) {
  int64_t hw = 1;
  for (size_t i = 2; i < s.rank(); ++i) hw *= s.dims[i];
  return hw;
}
}  // namespace

BatchNormTrain::BatchNormTrain(Device& device, int channels, float epsilon, float momentum)
    : channels_(channels),
      eps_(epsilon),
      momentum_(momentum),
      mean_(device, Shape{std::max(channels, 1)}),
      var_(device, Shape{std::max(channels, 1)}),
      sums_(device, Shape{2 * std::max(channels, 1)}),
      stats_(&device.pipeline("bn_stats.comp", 5, sizeof(StatsPush), {kReduceLocal, 1, 1})),
      stats4_(&device.pipeline("bn_stats.comp", 5, sizeof(StatsPush), {kReduceLocal, 1, 1, 1})),
      normalize_(&device.pipeline("batchnorm.comp", 6, sizeof(NormPush), {kLocal1D, 1, 1})),
      normalize4_(&device.pipeline("batchnorm.comp", 6, sizeof(NormPush), {kLocal1D, 1, 1, 1})),
      grad_reduce_(&device.pipeline("bn_grad_reduce.comp", 7, sizeof(GradPush), {kReduceLocal, 1, 1})),
      grad_reduce4_(&device.pipeline("bn_grad_reduce.comp", 7, sizeof(GradPush), {kReduceLocal, 1, 1, 1})),
      grad_input_(&device.pipeline("bn_grad_input.comp", 7, sizeof(GradPush), {64, 1, 1})),
      grad_input4_(&device.pipeline("bn_grad_input.comp", 7, sizeof(GradPush), {64, 1, 1, 1})) {
  check_shape(channels > 0, "BatchNormTrain", "channels must be > 0");
  check_shape(epsilon > 0 && momentum >= 0 && momentum <= 1, "BatchNormTrain",
              "epsilon must be > 0 and momentum in [0, 1]");
}

void BatchNormTrain::check_input(const Tensor& x, const char* what) const {
  const Shape& s = x.shape();
  check_shape(s.rank() >= 2 && s.dims[1] == channels_, "BatchNormTrain",
              std::string(what) + " " + s.str() + " does not have " + std::to_string(channels_) +
                  " channels on axis 1");
  to_i32(s.numel(), "BatchNormTrain size");
}

void BatchNormTrain::record_forward(Sequence& seq, const Tensor& x, const Tensor& gamma, const Tensor& beta,
                                    Tensor& running_mean, Tensor& running_var, Tensor& y,
                                    bool update_running) const {
  check_input(x, "input");
  check_output(y, x.shape(), "BatchNormTrain");
  for (const Tensor* t :
       {&gamma, &beta, static_cast<const Tensor*>(&running_mean), static_cast<const Tensor*>(&running_var)})
    check_shape(t->numel() == channels_, "BatchNormTrain",
                "gamma, beta and running statistics need " + std::to_string(channels_) + " values, got " +
                    t->shape().str());
  const Shape& s = x.shape();
  StatsPush sp{to_i32(s.dims[0], "N"), channels_, to_i32(spatial(s), "HW"), update_running ? 1 : 0,
               momentum_};
  seq.dispatch(sp.HW % 4 == 0 ? *stats4_ : *stats_,  // whole vec4s per plane: the shader's VEC4
               {&x.buffer(), &mean_.buffer(), &var_.buffer(), &running_mean.buffer(), &running_var.buffer()},
               &sp, sizeof(sp), 1, static_cast<uint32_t>(channels_), 1);
  record_inference(seq, x, gamma, beta, mean_, var_, y, eps_);  // normalized by the batch statistics
}

void BatchNormTrain::record_inference(Sequence& seq, const Tensor& x, const Tensor& gamma, const Tensor& beta,
                                      const Tensor& running_mean, const Tensor& running_var, Tensor& y,
                                      float eps) const {
  check_input(x, "input");
  check_output(y, x.shape(), "BatchNormTrain");
  NormPush np{to_i32(x.shape().dims[0], "N"), channels_, to_i32(spatial(x.shape()), "HW"), eps};
  const bool vec4 = np.HW % 4 == 0;  // four floats per invocation (the shaders' VEC4)
  seq.dispatch(vec4 ? *normalize4_ : *normalize_,
               {&x.buffer(), &gamma.buffer(), &beta.buffer(), &running_mean.buffer(), &running_var.buffer(),
                &y.buffer()},
               &np, sizeof(np), groups_for(vec4 ? np.HW / 4 : np.HW), static_cast<uint32_t>(channels_),
               static_cast<uint32_t>(np.N));
}

void BatchNormTrain::record_backward(Sequence& seq, const Tensor& x, const Tensor& dy, const Tensor& gamma,
                                     Tensor& dx, Tensor& dgamma, Tensor& dbeta, bool accumulate) const {
  check_input(x, "input");
  check_output(dy, x.shape(), "BatchNormTrain backward (dy)");
  check_output(dx, x.shape(), "BatchNormTrain backward (dx)");
  for (const Tensor* t : {&gamma, static_cast<const Tensor*>(&dgamma), static_cast<const Tensor*>(&dbeta)})
    check_shape(
        t->numel() == channels_, "BatchNormTrain",
        "gamma and its gradients need " + std::to_string(channels_) + " values, got " + t->shape().str());
  const Shape& s = x.shape();
  GradPush gp{to_i32(s.dims[0], "N"), channels_, to_i32(spatial(s), "HW"), accumulate ? 1 : 0, eps_};
  const bool vec4 = gp.HW % 4 == 0;  // whole vec4s per plane: the shaders' VEC4
  seq.dispatch(vec4 ? *grad_reduce4_ : *grad_reduce_,
               {&x.buffer(), &dy.buffer(), &mean_.buffer(), &var_.buffer(), &sums_.buffer(), &dgamma.buffer(),
                &dbeta.buffer()},
               &gp, sizeof(gp), 1, static_cast<uint32_t>(channels_), 1);
  seq.dispatch(vec4 ? *grad_input4_ : *grad_input_,
               {&x.buffer(), &dy.buffer(), &mean_.buffer(), &var_.buffer(), &gamma.buffer(), &sums_.buffer(),
                &dx.buffer()},
               &gp, sizeof(gp), groups_for(vec4 ? gp.HW / 4 : gp.HW), static_cast<uint32_t>(channels_),
               static_cast<uint32_t>(gp.N));
}

}  // namespace dpod::vk::ops
