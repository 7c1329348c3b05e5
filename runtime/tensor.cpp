#include "runtime/tensor.h"

#include <sstream>

namespace dpod::vk {

int64_t Shape::numel() const {
  int64_t n = 1;
  for (auto d : dims) n *= d;
  return n;
}

std::string Shape::str() const {
  std::ostringstream s;
  for (size_t i = 0; i < dims.size(); ++i) s << (i ? "x" : "") << dims[i];
  if (dims.empty()) s << "scalar";
  return s.str();
}

Tensor::Tensor(Device& device, Shape shape) : shape_(std::move(shape)) {
  for (auto d : shape_.dims)
    if (d < 0) throw Error("tensor shape " + shape_.str() + " has a negative dimension");
  uint64_t bytes = static_cast<uint64_t>(shape_.numel()) * 4;
  if (bytes > device.info().max_storage_buffer_range)
    throw Error("tensor " + shape_.str() + " (" + std::to_string(bytes >> 20) +
                " MiB) exceeds the device's storage buffer range of " +
                std::to_string(device.info().max_storage_buffer_range >> 20) + " MiB");
  buffer_ = std::make_shared<Buffer>(device, bytes, BufferKind::Device);
}

void Tensor::upload(const std::vector<float>& data) { upload(data.data(), data.size()); }

void Tensor::upload(const float* data, size_t count) {
  if (static_cast<int64_t>(count) != numel())
    throw Error("upload of " + std::to_string(count) + " values into a tensor of shape " + shape_.str());
  buffer_->write(data, count * 4);
}

std::vector<float> Tensor::download() const {
  std::vector<float> out(static_cast<size_t>(numel()));
  buffer_->read(out.data(), out.size() * 4);
  return out;
}

Tensor Tensor::view(Shape shape) const {
  if (shape.numel() != numel()) throw Error("cannot view a " + shape_.str() + " tensor as " + shape.str());
  return Tensor(buffer_, std::move(shape));
}

}  // namespace dpod::vk
