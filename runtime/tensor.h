// An fp32 tensor on the device: NCHW by convention (batch first), any rank up to 6 for generality.
// Data moves to and from the host with upload()/download(); the storage is a device Buffer.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "runtime/buffer.h"

namespace dpod::vk {

struct Shape {
  std::vector<int64_t> dims;
  Shape() = default;
  Shape(std::initializer_list<int64_t> d) : dims(d) {}
  explicit Shape(std::vector<int64_t> d) : dims(std::move(d)) {}
  int64_t numel() const;
  size_t rank() const { return dims.size(); }
  int64_t operator[](size_t i) const { return dims[i]; }
  // NCHW accessors; a lower-rank shape is read as padded on the left with 1s.
  int64_t n() const { return at_from_end(4); }
  int64_t c() const { return at_from_end(3); }
  int64_t h() const { return at_from_end(2); }
  int64_t w() const { return at_from_end(1); }
  bool operator==(const Shape& o) const { return dims == o.dims; }
  bool operator!=(const Shape& o) const { return dims != o.dims; }
  std::string str() const;  // "1x3x224x224"

 private:
  int64_t at_from_end(size_t k) const { return dims.size() >= k ? dims[dims.size() - k] : 1; }
};

class Tensor {
 public:
  Tensor(Device& device, Shape shape);
  const Shape& shape() const { return shape_; }
  int64_t numel() const { return shape_.numel(); }
  Buffer& buffer() { return *buffer_; }
  const Buffer& buffer() const { return *buffer_; }
  Device& device() const { return buffer_->device(); }

  void upload(const std::vector<float>& data);
  void upload(const float* data, size_t count);
  std::vector<float> download() const;
  // Same storage, another shape with the same element count (e.g. NxC into NxCx1x1).
  Tensor view(Shape shape) const;

 private:
  Tensor(std::shared_ptr<Buffer> b, Shape s) : buffer_(std::move(b)), shape_(std::move(s)) {}
  std::shared_ptr<Buffer> buffer_;
  Shape shape_;
};

}  // namespace dpod::vk
