#include "runtime/ops/gemm.h"

#include <cstdlib>

namespace dpod::vk::ops {
namespace {
struct GemmPush {
  int32_t M, N, K, sam, sak, sbk, sbn, scm, scn;
  float alpha, beta;
  int32_t has_c, relu;
};
constexpr uint32_t kTile = 4;
constexpr uint32_t kSgRows = 16, kSgCols = 4;

// As for convolution: the subgroup variant where the device's subgroups have one fixed size.
bool want_subgroup(const Device& d) {
  const char* env = std::getenv("DPOD_CONV");
  if (env && std::string(env) == "plain") return false;
  return d.info().fixed_subgroup_kernels();
}
}  // namespace

Gemm::Gemm(Device& device, const GemmParams& p) : p_(p), subgroup_(want_subgroup(device)) {
  const uint32_t sg = device.info().subgroup_size;
  pipeline_ = subgroup_ ? &device.pipeline("gemm_sg.comp", 4, sizeof(GemmPush), {sg, 1, 1, kSgRows, kSgCols, sg})
                        : &device.pipeline("gemm.comp", 4, sizeof(GemmPush), {16, 4, 1, kTile, kTile});
}

Shape Gemm::output_shape(const Shape& a, const Shape& b) const {
  check_shape(a.rank() == 2 && b.rank() == 2, "Gemm", "A and B must be 2-D, got " + a.str() + " and " + b.str());
  int64_t m = p_.trans_a ? a.dims[1] : a.dims[0], ka = p_.trans_a ? a.dims[0] : a.dims[1];
  int64_t kb = p_.trans_b ? b.dims[1] : b.dims[0], n = p_.trans_b ? b.dims[0] : b.dims[1];
  check_shape(ka == kb, "Gemm", "inner dimensions differ: A " + a.str() + ", B " + b.str());
  return Shape{m, n};
}

void Gemm::record(Sequence& seq, const Tensor& a, const Tensor& b, const Tensor* c, Tensor& y) const {
  Shape o = output_shape(a.shape(), b.shape());
  check_output(y, o, "Gemm");
  const int64_t M = o.dims[0], N = o.dims[1];
  const int64_t K = p_.trans_a ? a.shape().dims[0] : a.shape().dims[1];
  GemmPush g{};
  g.M = to_i32(M, "M");
  g.N = to_i32(N, "N");
  g.K = to_i32(K, "K");
  const int32_t lda = to_i32(a.shape().dims[1], "lda"), ldb = to_i32(b.shape().dims[1], "ldb");
  g.sam = p_.trans_a ? 1 : lda;
  g.sak = p_.trans_a ? lda : 1;
  g.sbk = p_.trans_b ? 1 : ldb;
  g.sbn = p_.trans_b ? ldb : 1;
  g.alpha = p_.alpha;
  g.beta = p_.beta;
  g.relu = p_.relu ? 1 : 0;
  g.has_c = c ? 1 : 0;
  if (c) {
    // Broadcast C to M x N (unidirectional, as ONNX): missing leading axes and axes of size 1 get stride 0.
    const Shape& cs = c->shape();
    int64_t cm = 1, cn = 1;
    if (cs.rank() == 1) cn = cs.dims[0];
    if (cs.rank() == 2) cm = cs.dims[0], cn = cs.dims[1];
    check_shape(cs.rank() <= 2 && (cm == 1 || cm == M) && (cn == 1 || cn == N), "Gemm",
                "C " + cs.str() + " does not broadcast to " + o.str());
    g.scn = cn == 1 ? 0 : 1;
    g.scm = cm == 1 ? 0 : to_i32(cn, "ldc");
  }
  const Buffer& cb = c ? c->buffer() : y.buffer();  // unused binding when there is no C
  if (subgroup_) {
    const uint32_t sg = pipeline_->local_size[0];
    seq.dispatch(*pipeline_, {&a.buffer(), &b.buffer(), &cb, &y.buffer()}, &g, sizeof(g),
                 groups_for((N + kSgCols - 1) / kSgCols, sg), groups_for(M, kSgRows), 1);
  } else {
    seq.dispatch(*pipeline_, {&a.buffer(), &b.buffer(), &cb, &y.buffer()}, &g, sizeof(g),
                 groups_for((N + kTile - 1) / kTile, 16), groups_for((M + kTile - 1) / kTile, 4), 1);
  }
}

FullyConnected::FullyConnected(Device& device, int in, int out, const std::vector<float>& weight,
                               const std::vector<float>& bias, bool relu)
    : in_(in),
      out_(out),
      weight_(device, Shape{out, in}),
      bias_(device, Shape{std::max<int64_t>(out, 1)}),
      has_bias_(!bias.empty()),
      gemm_(device, GemmParams{false, true, 1.0f, 1.0f, relu}) {
  check_shape(weight.size() == static_cast<size_t>(in) * out, "FullyConnected",
              "weight has " + std::to_string(weight.size()) + " values, expected " + std::to_string(out) + "x" +
                  std::to_string(in));
  check_shape(bias.empty() || bias.size() == static_cast<size_t>(out), "FullyConnected",
              "bias has " + std::to_string(bias.size()) + " values, expected " + std::to_string(out));
  weight_.upload(weight);
  if (has_bias_) bias_.upload(bias);
}

Shape FullyConnected::output_shape(const Shape& in) const {
  check_shape(in.numel() == in.dims[0] * in_, "FullyConnected",
              "input " + in.str() + " does not have " + std::to_string(in_) + " features per sample");
  return Shape{in.dims[0], out_};
}

void FullyConnected::record(Sequence& seq, const Tensor& in, Tensor& out) const {
  Shape o = output_shape(in.shape());
  check_output(out, o, "FullyConnected");
  Tensor x = in.view(Shape{in.shape().dims[0], in_});
  Tensor y = out.view(o);
  gemm_.record(seq, x, weight_, has_bias_ ? &bias_ : nullptr, y);
}

}  // namespace dpod::vk::ops
