// dpod import-onnx: converts a plain ONNX CNN into dpod's network file (runtime/onnx_import.h), recording
// the input convention that `dpod run` and `dpod train --encoder` apply to images.
#include <cstdio>
#include <sstream>

#include "cli.h"
#include "runtime/onnx_import.h"

namespace {
using namespace dpod;

std::array<float, 3> three_numbers(const cli::Args& a, const std::string& key) {
  std::array<float, 3> v{};
  std::string s = a.required(key);
  for (char& ch : s)
    if (ch == ',') ch = ' ';
  std::istringstream in(s);
  int n = 0;
  float x;
  while (in >> x) {
    if (n < 3) v[n] = x;
    ++n;
  }
  if (!in.eof()) n = -1;
  if (n == 1)
    v = {v[0], v[0], v[0]};
  else if (n != 3)
    throw cli::UsageError("--" + key + " expects one number or three (R,G,B), got '" + a.str(key) + "'");
  return v;
}

int run_import(const cli::Args& a) {
  a.allow_only({"out", "mean", "std", "size"}, {"bgr"});
  if (a.positional().size() != 1)
    throw cli::UsageError("give one ONNX file: dpod import-onnx MODEL.onnx --out NET.dpod");
  const std::string out = a.required("out");
  net::OnnxImportOptions o;
  if (a.has("mean")) o.convention.mean = three_numbers(a, "mean"), o.convention_given = true;
  if (a.has("std")) o.convention.std = three_numbers(a, "std"), o.convention_given = true;
  if (a.has("bgr")) o.convention.channels = "BGR", o.convention_given = true;
  for (float s : o.convention.std)
    if (!(s > 0)) throw cli::UsageError("--std must be positive");
  if (a.has("size") && std::sscanf(a.str("size").c_str(), "%dx%d", &o.width, &o.height) != 2)
    throw cli::UsageError("--size expects WxH, e.g. 320x240");
  net::Description d = net::import_onnx(a.positional()[0], o);
  net::save(d, out);
  size_t params = 0;
  for (const auto& l : d.layers)
    for (const auto& [k, w] : l.weights) params += w.size();
  const auto& in = d.layers[0].params.at("shape");
  const net::InputConvention c = net::InputConvention::of(d);
  std::printf("%s: %zu layers, %.2f M parameters, input %s %lldx%lld, outputs", out.c_str(),
              d.layers.size() - 1, params / 1e6, c.channels.c_str(), (long long)in[3].get<int64_t>(),
              (long long)in[2].get<int64_t>());
  for (const auto& name : d.outputs) std::printf(" %s", name.c_str());
  std::printf("\ninput convention: (pixel - [%g, %g, %g]) / [%g, %g, %g], pixels 0..255%s\n", c.mean[0],
              c.mean[1], c.mean[2], c.std[0], c.std[1], c.std[2],
              o.convention_given                              ? ""
              : d.metadata["input"].value("recorded", false) ? " (from the file's metadata)"
                                                              : " (torchvision's ImageNet default: give --mean and "
                                                                "--std if the model was trained with another)");
  return 0;
}
}  // namespace

DPOD_COMMAND("import-onnx", "MODEL.onnx --out NET.dpod [--mean M|R,G,B] [--std S|R,G,B] [--bgr] [--size WxH]",
             "Convert an ONNX CNN into a dpod network file (input convention default: torchvision's ImageNet "
             "mean/std, RGB)",
             run_import);
