#include "runtime/network_file.h"

#include <zlib.h>

#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace dpod::net {
namespace {

constexpr char kMagic[8] = {'D', 'P', 'O', 'D', 'N', 'E', 'T', '\0'};

template <typename T>
void put(std::string& s, T v) {
  s.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

template <typename T>
T get(const std::string& s, size_t& pos, const std::string& what) {
  if (pos + sizeof(T) > s.size()) throw std::runtime_error(what + ": truncated network file");
  T v;
  std::memcpy(&v, s.data() + pos, sizeof(T));
  pos += sizeof(T);
  return v;
}

}  // namespace

const Layer* Description::find(const std::string& name) const {
  for (const auto& l : layers)
    if (l.name == name) return &l;
  return nullptr;
}

std::vector<std::string> copy_matching_weights(Description& dst, const Description& src) {
  std::vector<std::string> kept;
  for (Layer& l : dst.layers) {
    if (l.weights.empty()) continue;
    const Layer* s = src.find(l.name);
    bool same = s && s->type == l.type && s->params == l.params && s->weights.size() == l.weights.size();
    for (const auto& [key, w] : l.weights) {
      if (!same) break;
      const auto it = s->weights.find(key);
      same = it != s->weights.end() && it->second.size() == w.size();
    }
    if (!same) {
      kept.push_back(l.name);
      continue;
    }
    for (auto& [key, w] : l.weights) w = s->weights.at(key);
  }
  return kept;
}

// zlib's CRC-32 (the same polynomial and conventions as PNG and gzip); crc32_z takes 64-bit lengths.
uint32_t crc32(const void* data, size_t bytes, uint32_t crc) {
  return static_cast<uint32_t>(::crc32_z(crc, static_cast<const Bytef*>(data), bytes));
}

std::string serialize(const Description& d) {
  nlohmann::json h;
  h["name"] = d.name;
  h["metadata"] = d.metadata;
  h["outputs"] = d.outputs;
  std::vector<float> blob;
  nlohmann::json layers = nlohmann::json::array();
  for (const auto& l : d.layers) {
    nlohmann::json j{{"name", l.name}, {"type", l.type}, {"inputs", l.inputs}, {"params", l.params}};
    nlohmann::json w = nlohmann::json::object();
    for (const auto& [k, v] : l.weights) {
      w[k] = {blob.size(), v.size()};
      blob.insert(blob.end(), v.begin(), v.end());
    }
    j["weights"] = w;
    layers.push_back(j);
  }
  h["layers"] = layers;
  nlohmann::json blobs = nlohmann::json::object();
  for (const auto& [k, v] : d.blobs) {
    blobs[k] = {blob.size(), v.size()};
    blob.insert(blob.end(), v.begin(), v.end());
  }
  h["blobs"] = blobs;
  std::string header = h.dump();
  std::string out(kMagic, 8);
  put<uint32_t>(out, kFormatVersion);
  put<uint32_t>(out, static_cast<uint32_t>(header.size()));
  out += header;
  put<uint64_t>(out, blob.size() * 4);
  out.append(reinterpret_cast<const char*>(blob.data()), blob.size() * 4);
  put<uint32_t>(out, crc32(out.data(), out.size()));
  return out;
}

Description parse(const std::string& s, const std::string& what) {
  if (s.size() < 8 || std::memcmp(s.data(), kMagic, 8) != 0)
    throw std::runtime_error(what + ": not a dpod network file (bad magic)");
  size_t pos = 8;
  uint32_t version = get<uint32_t>(s, pos, what);
  if (version == 0 || version > kFormatVersion)
    throw std::runtime_error(what + ": network format version " + std::to_string(version) +
                             " is not supported (this dpod reads up to " + std::to_string(kFormatVersion) + ")");
  uint32_t hbytes = get<uint32_t>(s, pos, what);
  if (pos + hbytes > s.size()) throw std::runtime_error(what + ": truncated network file (header)");
  std::string header = s.substr(pos, hbytes);
  pos += hbytes;
  uint64_t wbytes = get<uint64_t>(s, pos, what);
  if (wbytes % 4 != 0 || wbytes > s.size() - pos)
    throw std::runtime_error(what + ": truncated network file (weights)");
  const size_t weights_at = pos;
  pos += wbytes;
  if (s.size() != pos + 4) throw std::runtime_error(what + ": truncated or padded network file (checksum)");
  uint32_t stored = get<uint32_t>(s, pos, what);
  if (stored != crc32(s.data(), s.size() - 4))
    throw std::runtime_error(what + ": checksum mismatch: the network file is corrupt");
  const size_t nfloats = wbytes / 4;

  Description d;
  try {
    nlohmann::json h = nlohmann::json::parse(header);
    d.name = h.value("name", "network");
    d.metadata = h.value("metadata", nlohmann::json::object());
    d.outputs = h.at("outputs").get<std::vector<std::string>>();
    for (const auto& j : h.at("layers")) {
      Layer l;
      l.name = j.at("name").get<std::string>();
      l.type = j.at("type").get<std::string>();
      l.inputs = j.at("inputs").get<std::vector<std::string>>();
      l.params = j.value("params", nlohmann::json::object());
      for (const auto& [k, v] : j.at("weights").items()) {
        uint64_t off = v.at(0).get<uint64_t>(), cnt = v.at(1).get<uint64_t>();
        if (off > nfloats || cnt > nfloats - off)
          throw std::runtime_error("layer '" + l.name + "': weight '" + k + "' lies outside the weight data");
        std::vector<float> w(cnt);
        std::memcpy(w.data(), s.data() + weights_at + off * 4, cnt * 4);
        l.weights[k] = std::move(w);
      }
      d.layers.push_back(std::move(l));
    }
    const nlohmann::json blobs = h.value("blobs", nlohmann::json::object());  // a named copy: items() borrows
    for (const auto& [k, v] : blobs.items()) {
      uint64_t off = v.at(0).get<uint64_t>(), cnt = v.at(1).get<uint64_t>();
      if (off > nfloats || cnt > nfloats - off) throw std::runtime_error("blob '" + k + "' lies outside the weight data");
      std::vector<float> w(cnt);
      std::memcpy(w.data(), s.data() + weights_at + off * 4, cnt * 4);
      d.blobs[k] = std::move(w);
    }
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(what + ": malformed network header: " + e.what());
  } catch (const std::runtime_error& e) {
    throw std::runtime_error(what + ": " + e.what());
  }
  return d;
}

void save(const Description& d, const std::string& path) {
  std::string bytes = serialize(d);
  // Written beside the old file, flushed to the disk, then renamed over it: a process killed at any moment
  // (tests/kill_checkpoint.sh) or a power cut leaves either the old file or the new one, never a torn one.
  std::string tmp = path + ".tmp";
  FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error(path + ": cannot write (" + std::strerror(errno) + ")");
  const bool written = std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size() && std::fflush(f) == 0 &&
                       ::fsync(fileno(f)) == 0;
  const int err = errno;
  if (std::fclose(f) != 0 || !written) {
    std::remove(tmp.c_str());
    throw std::runtime_error(path + ": write failed (" + std::strerror(written ? errno : err) + ")");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw std::runtime_error(path + ": could not replace it with " + tmp + ": " + ec.message());
}

Description load(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error(path + ": cannot open network file");
  std::ostringstream s;
  s << f.rdbuf();
  return parse(s.str(), path);
}

std::string Builder::add_layer(Layer l, const std::string& prefix) {
  if (l.name.empty()) l.name = prefix + std::to_string(counter_++);
  if (d_.find(l.name)) throw std::runtime_error("network builder: duplicate layer name '" + l.name + "'");
  d_.layers.push_back(std::move(l));
  return d_.layers.back().name;
}

std::string Builder::input(const std::string& name, std::vector<int64_t> shape) {
  Layer l{name, "input", {}, {{"shape", shape}}, {}};
  return add_layer(std::move(l), "input");
}

std::string Builder::conv(const std::string& x, int in_ch, int out_ch, int k, int stride, int pad, bool bias,
                          std::vector<float> weight, std::vector<float> b, const std::string& name) {
  Layer l{name, "conv2d", {x}, {{"in", in_ch}, {"out", out_ch}, {"kernel", k}, {"stride", stride}, {"pad", pad}}, {}};
  l.weights["weight"] = std::move(weight);
  if (bias) l.weights["bias"] = std::move(b);
  return add_layer(std::move(l), "conv");
}

std::string Builder::batchnorm(const std::string& x, std::vector<float> scale, std::vector<float> bias,
                               std::vector<float> mean, std::vector<float> var, float eps, const std::string& name) {
  Layer l{name, "batchnorm", {x}, {{"eps", eps}}, {}};
  l.weights["scale"] = std::move(scale);
  l.weights["bias"] = std::move(bias);
  l.weights["mean"] = std::move(mean);
  l.weights["var"] = std::move(var);
  return add_layer(std::move(l), "bn");
}

std::string Builder::relu(const std::string& x, const std::string& name) {
  return add_layer(Layer{name, "relu", {x}, nlohmann::json::object(), {}}, "relu");
}
std::string Builder::maxpool(const std::string& x, int k, int stride, int pad, const std::string& name) {
  return add_layer(Layer{name, "maxpool", {x}, {{"kernel", k}, {"stride", stride}, {"pad", pad}}, {}}, "pool");
}
std::string Builder::upsample(const std::string& x, float scale, const std::string& name) {
  return add_layer(Layer{name, "upsample", {x}, {{"scale", scale}}, {}}, "up");
}
std::string Builder::concat(const std::vector<std::string>& xs, const std::string& name) {
  return add_layer(Layer{name, "concat", xs, {{"axis", 1}}, {}}, "cat");
}
std::string Builder::add(const std::string& a, const std::string& b, const std::string& name) {
  return add_layer(Layer{name, "add", {a, b}, nlohmann::json::object(), {}}, "add");
}
std::string Builder::global_avgpool(const std::string& x, const std::string& name) {
  return add_layer(Layer{name, "global_avgpool", {x}, nlohmann::json::object(), {}}, "gap");
}
std::string Builder::fc(const std::string& x, int in, int out, std::vector<float> weight, std::vector<float> bias,
                        const std::string& name) {
  Layer l{name, "fc", {x}, {{"in", in}, {"out", out}}, {}};
  l.weights["weight"] = std::move(weight);
  if (!bias.empty()) l.weights["bias"] = std::move(bias);
  return add_layer(std::move(l), "fc");
}
std::string Builder::softmax(const std::string& x, const std::string& name) {
  return add_layer(Layer{name, "softmax", {x}, {{"axis", 1}}, {}}, "softmax");
}
std::string Builder::argmax(const std::string& x, const std::string& name) {
  return add_layer(Layer{name, "argmax", {x}, {{"axis", 1}}, {}}, "argmax");
}

}  // namespace dpod::net
