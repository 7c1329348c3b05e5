#include "runtime/ops/pixel_select.h"

namespace dpod::vk::ops {
namespace {
constexpr uint32_t kSelectLocal = 256;  // one workgroup; at most the shader's kMaxLocal

// C (channels) and P (pixels per image) of an N x C x H x W tensor, checked against the gathered shape.
struct Columns {
  int32_t C, P, M;
};
Columns columns(const Tensor& x, const Tensor& idx, const Tensor& g, const char* op) {
  const Shape& s = x.shape();
  check_shape(s.rank() == 4, op, "expects an N x C x H x W tensor, got " + s.str());
  const Shape& gs = g.shape();
  check_shape(gs.rank() == 4 && gs.n() == 1 && gs.c() == s.c() && gs.h() == 1 && gs.w() == idx.numel(), op,
              "gathered tensor " + gs.str() + " must be 1 x " + std::to_string(s.c()) + " x 1 x " +
                  std::to_string(idx.numel()));
  return {to_i32(s.c(), op), to_i32(s.h() * s.w(), op), to_i32(idx.numel(), op)};
}
}  // namespace

void record_select_pixels(Sequence& seq, const Tensor& labels_u, const Tensor& labels_v, int classes,
                          int32_t ignore, Tensor& idx, Tensor& out_u, Tensor& out_v) {
  check_shape(labels_u.numel() == labels_v.numel(), "SelectPixels", "u and v labels differ in size");
  check_shape(out_u.numel() == idx.numel() && out_v.numel() == idx.numel() && idx.numel() > 0, "SelectPixels",
              "index and label outputs must have the same (non-zero) size");
  int32_t p[4] = {to_i32(labels_u.numel(), "SelectPixels"), to_i32(idx.numel(), "SelectPixels"), classes,
                  ignore};
  const auto& pl = seq.device().pipeline("select_pixels.comp", 5, sizeof(p), {kSelectLocal, 1, 1});
  seq.dispatch(pl, {&labels_u.buffer(), &labels_v.buffer(), &idx.buffer(), &out_u.buffer(), &out_v.buffer()},
               p, sizeof(p), 1);
}

void record_gather_pixels(Sequence& seq, const Tensor& x, const Tensor& idx, Tensor& out) {
  const Columns c = columns(x, idx, out, "GatherPixels");
  int32_t p[3] = {c.C, c.P, c.M};
  const auto& pl = seq.device().pipeline("gather_pixels.comp", 3, sizeof(p), {kLocal1D, 1, 1});
  seq.dispatch_linear(pl, {&x.buffer(), &idx.buffer(), &out.buffer()}, p, sizeof(p), int64_t(c.C) * c.M);
}

void record_scatter_pixels(Sequence& seq, const Tensor& g, const Tensor& idx, Tensor& dx, bool accumulate) {
  const Columns c = columns(dx, idx, g, "ScatterPixels");
  if (!accumulate) seq.fill_zero(dx.buffer());
  int32_t p[3] = {c.C, c.P, c.M};
  const auto& pl = seq.device().pipeline("scatter_pixels.comp", 3, sizeof(p), {kLocal1D, 1, 1});
  seq.dispatch_linear(pl, {&g.buffer(), &idx.buffer(), &dx.buffer()}, p, sizeof(p), int64_t(c.C) * c.M);
}

}  // namespace dpod::vk::ops
