// The network description: layers (name, type, inputs, parameters, named weight arrays) and the file
// format that stores them. A file is
//   "DPODNET\0" | u32 version | u32 header bytes | header (JSON) | u64 weight bytes | f32 weights | u32 CRC-32
// where the CRC covers every byte before it. The JSON lists the layers in execution order, each weight as
// [offset, count] into the float array; "blobs" lists the extra arrays the same way. Readers reject a wrong magic, a newer version, a truncated file, a
// checksum mismatch and weights out of range, with a message naming the file and the layer.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace dpod::net {

constexpr uint32_t kFormatVersion = 1;

struct Layer {
  std::string name;
  // input conv2d batchnorm relu clip scale_shift maxpool avgpool upsample concat add global_avgpool flatten
  // fc softmax argmax
  std::string type;
  std::vector<std::string> inputs;
  nlohmann::json params = nlohmann::json::object();
  std::map<std::string, std::vector<float>> weights;
};

struct Description {
  std::string name = "network";
  nlohmann::json metadata = nlohmann::json::object();  // free-form: architecture, training settings, objects
  std::vector<Layer> layers;
  std::vector<std::string> outputs;
  // Named float arrays that are not layer weights (a detector's correspondence tables, a trainer's
  // optimizer state), stored in the same checksummed weight data.
  std::map<std::string, std::vector<float>> blobs;
  const Layer* find(const std::string& name) const;
};

// Fine-tuning from another model: copies the weights (and batch-norm statistics) of every layer of `dst`
// that `src` has under the same name and type, with the same parameters and weight sizes. A detector
// trained on other objects shares everything but the mask head's last layer (objects + 1 channels).
// Returns the names of dst's layers with weights that kept their own.
std::vector<std::string> copy_matching_weights(Description& dst, const Description& src);

uint32_t crc32(const void* data, size_t bytes, uint32_t crc = 0);

// Serialises to bytes / parses bytes (`what` names the source in errors).
std::string serialize(const Description& d);
Description parse(const std::string& bytes, const std::string& what);
// Writes atomically (to FILE.tmp, then rename) so an interrupted save never leaves a half-written file.
void save(const Description& d, const std::string& path);
Description load(const std::string& path);

// Building descriptions in code: each call appends a layer and returns its name.
class Builder {
 public:
  explicit Builder(std::string name = "network") { d_.name = std::move(name); }
  std::string input(const std::string& name, std::vector<int64_t> shape);
  std::string conv(const std::string& x, int in_ch, int out_ch, int k, int stride, int pad, bool bias,
                   std::vector<float> weight, std::vector<float> b = {}, const std::string& name = "");
  std::string batchnorm(const std::string& x, std::vector<float> scale, std::vector<float> bias,
                        std::vector<float> mean, std::vector<float> var, float eps = 1e-5f,
                        const std::string& name = "");
  std::string relu(const std::string& x, const std::string& name = "");
  std::string maxpool(const std::string& x, int k, int stride, int pad, const std::string& name = "");
  std::string upsample(const std::string& x, float scale = 2.0f, const std::string& name = "");
  std::string concat(const std::vector<std::string>& xs, const std::string& name = "");
  std::string add(const std::string& a, const std::string& b, const std::string& name = "");
  std::string global_avgpool(const std::string& x, const std::string& name = "");
  std::string fc(const std::string& x, int in, int out, std::vector<float> weight, std::vector<float> bias,
                 const std::string& name = "");
  std::string softmax(const std::string& x, const std::string& name = "");
  std::string argmax(const std::string& x, const std::string& name = "");
  void output(const std::string& x) { d_.outputs.push_back(x); }
  Description& description() { return d_; }

 private:
  std::string add_layer(Layer l, const std::string& prefix);
  Description d_;
  int counter_ = 0;
};

}  // namespace dpod::net
