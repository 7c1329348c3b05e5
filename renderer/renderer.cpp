#include "renderer/renderer.h"

#include <Eigen/Geometry>
#include <chrono>
#include <cstring>
#include <opencv2/imgproc.hpp>

#include "renderer/vk_image.h"
#include "runtime/pipeline.h"
#include "runtime/sequence.h"

namespace dpod::render {
namespace {

// Attachment order = fragment shader output locations.
enum Attachment { kRgb = 0, kDepth, kIds, kCorr, kXyz, kColorCount };
constexpr VkFormat kFormats[kColorCount] = {VK_FORMAT_R8G8B8A8_UNORM, VK_FORMAT_R32_SFLOAT,
                                            VK_FORMAT_R16G16_UINT, VK_FORMAT_R8G8B8A8_UINT,
                                            VK_FORMAT_R32G32B32A32_SFLOAT};
constexpr uint32_t kTexelBytes[kColorCount] = {4, 4, 4, 4, 16};
constexpr uint32_t kVertexFloats = 14;  // position 3, normal 3, colour 3, texcoord 2, correspondence 3
constexpr uint32_t kMaxLights = 8;

struct DrawPush {
  float model_view[16];  // column-major
  float proj_a[4];
  float proj_b[4];
  uint32_t object_id, instance_id, flags;
};
static_assert(sizeof(DrawPush) == 108, "push constants must match render_mesh.vert");

// The fragment stage's per-frame shading (render_mesh.frag: a read-only storage buffer, std430).
struct FrameShading {
  float ambient[4];
  float params[4];
  float light_pos[kMaxLights][4];
  float light_color[kMaxLights][4];
};

struct UnpackPush {
  uint32_t pixels, channels, bits, word_offset;
  float scale;
};

void make_module(VkDevice d, const char* name, vk::UniqueShaderModule& m) {
  auto code = shaders::spirv(name);
  VkShaderModuleCreateInfo ci{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
  ci.codeSize = code.size() * 4;
  ci.pCode = code.data();
  VK_CHECK(vkCreateShaderModule(d, &ci, nullptr, m.out()));
}

}  // namespace

// ---- Camera
// ------------------------------------------------------------------------------------------------

Camera Camera::from_K(const Eigen::Matrix3d& K, int width, int height) {
  Camera c;
  c.fx = K(0, 0), c.fy = K(1, 1), c.cx = K(0, 2), c.cy = K(1, 2), c.skew = K(0, 1);
  c.width = width, c.height = height;
  return c;
}

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d K;
  K << fx, skew, cx, 0, fy, cy, 0, 0, 1;
  return K;
}

Camera Camera::crop(int x0, int y0, int w, int h) const {
  Camera c = *this;
  c.cx -= x0, c.cy -= y0, c.width = w, c.height = h;
  return c;
}

Camera Camera::bop_pixel_centres() const {
  Camera c = *this;
  c.cx -= 0.5, c.cy -= 0.5;
  return c;
}

// OpenCV puts image coordinate u = fx x/z + skew y/z + cx at the centre of pixel u; Vulkan's pixel centres
// are at window coordinate i + 0.5 and window x = (x_ndc + 1) W / 2 (y likewise, y down with a positive
// viewport height). So x_ndc = (2 u + 1) / W - 1, which is linear in (x, y, z) / z: clip x = (2fx/W) x +
// (2skew/W) y
// + ((2cx + 1)/W - 1) z with clip w = z. Depth: z_ndc = A + B / z maps near -> 0 and far -> 1.
Eigen::Matrix4d Camera::clip_from_camera() const {
  const double W = width, H = height, n = near_mm, f = far_mm;
  Eigen::Matrix4d P = Eigen::Matrix4d::Zero();
  P(0, 0) = 2 * fx / W, P(0, 1) = 2 * skew / W, P(0, 2) = (2 * cx + 1) / W - 1;
  P(1, 1) = 2 * fy / H, P(1, 2) = (2 * cy + 1) / H - 1;
  P(2, 2) = f / (f - n), P(2, 3) = -n * f / (f - n);
  P(3, 2) = 1;
  return P;
}

Pose look_at(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  // Camera axes in model coordinates: z forward, y down (against `up`), x = y cross z (right).
  const Eigen::Vector3d z = (target - eye).normalized();
  Eigen::Vector3d y = -up + up.dot(z) * z;
  if (y.norm() < 1e-9) y = z.unitOrthogonal();  // looking along `up`: any image orientation will do
  y.normalize();
  const Eigen::Vector3d x = y.cross(z);
  Pose p;
  p.R.row(0) = x.transpose(), p.R.row(1) = y.transpose(), p.R.row(2) = z.transpose();
  p.t = -p.R * eye;
  return p;
}

// ---- Device resources ------------------------------------------------------------------------------------

GpuMesh::~GpuMesh() = default;

struct Renderer::Targets {
  Targets(vk::Device& d, VkRenderPass pass, VkFormat depth_format, int w, int h)
      : device(d), width(w), height(h) {
    const VkImageUsageFlags color_usage =
        VK_IMAGE_USAGE_COLOR_ATTACHMENT_BIT | VK_IMAGE_USAGE_TRANSFER_SRC_BIT;
    VkImageView views[kColorCount + 1];
    for (int i = 0; i < kColorCount; ++i) {
      color[i] = std::make_unique<GpuImage>(d, w, h, kFormats[i], color_usage, VK_IMAGE_ASPECT_COLOR_BIT);
      views[i] = color[i]->view();
    }
    depth = std::make_unique<GpuImage>(d, w, h, depth_format, VK_IMAGE_USAGE_DEPTH_STENCIL_ATTACHMENT_BIT,
                                       VK_IMAGE_ASPECT_DEPTH_BIT);
    views[kColorCount] = depth->view();
    VkFramebufferCreateInfo fci{VK_STRUCTURE_TYPE_FRAMEBUFFER_CREATE_INFO};
    fci.renderPass = pass;
    fci.attachmentCount = kColorCount + 1;
    fci.pAttachments = views;
    fci.width = w, fci.height = h, fci.layers = 1;
    VK_CHECK(vkCreateFramebuffer(d.handle(), &fci, nullptr, framebuffer.out()));
    uint64_t offset = 0;
    for (int i = 0; i < kColorCount; ++i) host_offset[i] = offset, offset += uint64_t(w) * h * kTexelBytes[i];
    host = std::make_unique<vk::Buffer>(d, offset, vk::BufferKind::Staging);
    // rgb, ids and corr words, one region each, for the unpack shader.
    packed = std::make_unique<vk::Buffer>(d, uint64_t(w) * h * 4 * 3, vk::BufferKind::Device);
  }
  vk::Device& device;
  int width, height;
  std::unique_ptr<GpuImage> color[kColorCount];
  std::unique_ptr<GpuImage> depth;
  vk::UniqueFramebuffer framebuffer{device};  // destroyed before the images
  uint64_t host_offset[kColorCount];
  std::unique_ptr<vk::Buffer> host, packed;
};

Renderer::Renderer(vk::Device& device)
    : device_(device),
      render_pass_(device),
      frame_layout_(device),
      texture_layout_(device),
      pipeline_layout_(device),
      pipeline_(device),
      vert_(device),
      frag_(device),
      sampler_(device),
      frame_pool_(device),
      queries_(device) {
  VkDevice d = device.handle();
  if (device.limits().maxColorAttachments < kColorCount)
    throw vk::Error("the renderer needs " + std::to_string(kColorCount) + " colour attachments; device '" +
                    device.info().name + "' allows " + std::to_string(device.limits().maxColorAttachments));
  {  // a throw below destroys what was made (vk_handle.h)
    // Depth format: D32 when the device can, else the mandatory 24-bit one.
    depth_format_ = VK_FORMAT_UNDEFINED;
    for (VkFormat f : {VK_FORMAT_D32_SFLOAT, VK_FORMAT_X8_D24_UNORM_PACK32, VK_FORMAT_D24_UNORM_S8_UINT}) {
      VkFormatProperties p{};
      vkGetPhysicalDeviceFormatProperties(device.physical(), f, &p);
      if (p.optimalTilingFeatures & VK_FORMAT_FEATURE_DEPTH_STENCIL_ATTACHMENT_BIT) {
        depth_format_ = f;
        break;
      }
    }
    if (depth_format_ == VK_FORMAT_UNDEFINED) throw vk::Error("no depth attachment format on this device");

    VkAttachmentDescription att[kColorCount + 1]{};
    VkAttachmentReference refs[kColorCount];
    for (int i = 0; i <= kColorCount; ++i) {
      att[i].format = i < kColorCount ? kFormats[i] : depth_format_;
      att[i].samples = VK_SAMPLE_COUNT_1_BIT;
      att[i].loadOp = VK_ATTACHMENT_LOAD_OP_CLEAR;
      att[i].storeOp = i < kColorCount ? VK_ATTACHMENT_STORE_OP_STORE : VK_ATTACHMENT_STORE_OP_DONT_CARE;
      att[i].stencilLoadOp = VK_ATTACHMENT_LOAD_OP_DONT_CARE;
      att[i].stencilStoreOp = VK_ATTACHMENT_STORE_OP_DONT_CARE;
      att[i].initialLayout = VK_IMAGE_LAYOUT_UNDEFINED;  // everything is cleared
      att[i].finalLayout = i < kColorCount ? VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL
                                           : VK_IMAGE_LAYOUT_DEPTH_STENCIL_ATTACHMENT_OPTIMAL;
      if (i < kColorCount) refs[i] = {uint32_t(i), VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL};
    }
    VkAttachmentReference depth_ref{kColorCount, VK_IMAGE_LAYOUT_DEPTH_STENCIL_ATTACHMENT_OPTIMAL};
    VkSubpassDescription sub{};
    sub.pipelineBindPoint = VK_PIPELINE_BIND_POINT_GRAPHICS;
    sub.colorAttachmentCount = kColorCount;
    sub.pColorAttachments = refs;
    sub.pDepthStencilAttachment = &depth_ref;
    VkSubpassDependency deps[2]{};
    // Before: the previous frame's copies out of these images must finish before they are cleared.
    deps[0] = {VK_SUBPASS_EXTERNAL,
               0,
               VK_PIPELINE_STAGE_TRANSFER_BIT,
               VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT | VK_PIPELINE_STAGE_EARLY_FRAGMENT_TESTS_BIT,
               0,
               VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT | VK_ACCESS_DEPTH_STENCIL_ATTACHMENT_WRITE_BIT,
               0};
    // After: attachment writes visible to the copies into buffers.
    deps[1] = {0,
               VK_SUBPASS_EXTERNAL,
               VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT,
               VK_PIPELINE_STAGE_TRANSFER_BIT,
               VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT,
               VK_ACCESS_TRANSFER_READ_BIT,
               0};
    VkRenderPassCreateInfo rci{VK_STRUCTURE_TYPE_RENDER_PASS_CREATE_INFO};
    rci.attachmentCount = kColorCount + 1;
    rci.pAttachments = att;
    rci.subpassCount = 1;
    rci.pSubpasses = &sub;
    rci.dependencyCount = 2;
    rci.pDependencies = deps;
    VK_CHECK(vkCreateRenderPass(d, &rci, nullptr, render_pass_.out()));

    VkDescriptorSetLayoutBinding fb{0, VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, 1, VK_SHADER_STAGE_FRAGMENT_BIT,
                                    nullptr};
    VkDescriptorSetLayoutCreateInfo lci{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
    lci.bindingCount = 1;
    lci.pBindings = &fb;
    VK_CHECK(vkCreateDescriptorSetLayout(d, &lci, nullptr, frame_layout_.out()));
    VkDescriptorSetLayoutBinding tb{0, VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER, 1,
                                    VK_SHADER_STAGE_FRAGMENT_BIT, nullptr};
    lci.pBindings = &tb;
    VK_CHECK(vkCreateDescriptorSetLayout(d, &lci, nullptr, texture_layout_.out()));
    VkDescriptorSetLayout sets[2] = {frame_layout_, texture_layout_};
    VkPushConstantRange range{VK_SHADER_STAGE_VERTEX_BIT | VK_SHADER_STAGE_FRAGMENT_BIT, 0, sizeof(DrawPush)};
    VkPipelineLayoutCreateInfo plci{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
    plci.setLayoutCount = 2;
    plci.pSetLayouts = sets;
    plci.pushConstantRangeCount = 1;
    plci.pPushConstantRanges = &range;
    VK_CHECK(vkCreatePipelineLayout(d, &plci, nullptr, pipeline_layout_.out()));
    create_pipeline();

    VkSamplerCreateInfo sci{VK_STRUCTURE_TYPE_SAMPLER_CREATE_INFO};
    sci.magFilter = sci.minFilter = VK_FILTER_LINEAR;
    sci.addressModeU = sci.addressModeV = sci.addressModeW = VK_SAMPLER_ADDRESS_MODE_REPEAT;
    sci.maxLod = 0;
    VK_CHECK(vkCreateSampler(d, &sci, nullptr, sampler_.out()));

    frame_shading_ = std::make_unique<vk::Buffer>(device, sizeof(FrameShading), vk::BufferKind::Device);
    VkDescriptorPoolSize ps{VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, 1};
    VkDescriptorPoolCreateInfo pci{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
    pci.maxSets = 1;
    pci.poolSizeCount = 1;
    pci.pPoolSizes = &ps;
    VK_CHECK(vkCreateDescriptorPool(d, &pci, nullptr, frame_pool_.out()));
    VkDescriptorSetAllocateInfo ai{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
    ai.descriptorPool = frame_pool_;
    ai.descriptorSetCount = 1;
    ai.pSetLayouts = frame_layout_.ptr();
    VK_CHECK(vkAllocateDescriptorSets(d, &ai, &frame_set_));
    VkDescriptorBufferInfo bi{frame_shading_->handle(), 0, sizeof(FrameShading)};
    VkWriteDescriptorSet w{VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
    w.dstSet = frame_set_;
    w.descriptorCount = 1;
    w.descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    w.pBufferInfo = &bi;
    vkUpdateDescriptorSets(d, 1, &w, 0, nullptr);

    white_ = std::make_unique<GpuImage>(device, 1, 1, VK_FORMAT_R8G8B8A8_UNORM,
                                        VK_IMAGE_USAGE_SAMPLED_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT,
                                        VK_IMAGE_ASPECT_COLOR_BIT);
    const uint32_t white = 0xffffffffu;
    white_->upload(&white, 4);

    // Timestamps, when the queue family has them: GPU time of the pass and of the copies.
    uint32_t nf = 0;
    vkGetPhysicalDeviceQueueFamilyProperties(device.physical(), &nf, nullptr);
    std::vector<VkQueueFamilyProperties> fams(nf);
    vkGetPhysicalDeviceQueueFamilyProperties(device.physical(), &nf, fams.data());
    if (fams[device.queue_family()].timestampValidBits > 0 && device.limits().timestampPeriod > 0) {
      VkQueryPoolCreateInfo qci{VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO};
      qci.queryType = VK_QUERY_TYPE_TIMESTAMP;
      qci.queryCount = 3;
      VK_CHECK(vkCreateQueryPool(d, &qci, nullptr, queries_.out()));
      timestamp_ns_ = device.limits().timestampPeriod;
    }
  }
}

Renderer::~Renderer() {
  if (device_.hung()) return;  // the device may still be using everything (Device::hung): leak it
  vkDeviceWaitIdle(device_.handle());
  // The members go in reverse order: targets, white, frame buffer, then the handles (vk_handle.h).
}

void Renderer::create_pipeline() {
  VkDevice d = device_.handle();
  make_module(d, "render_mesh.vert", vert_);
  make_module(d, "render_mesh.frag", frag_);
  VkPipelineShaderStageCreateInfo stages[2]{};
  stages[0] = {VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO,
               nullptr,
               0,
               VK_SHADER_STAGE_VERTEX_BIT,
               vert_,
               "main",
               nullptr};
  stages[1] = {VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO,
               nullptr,
               0,
               VK_SHADER_STAGE_FRAGMENT_BIT,
               frag_,
               "main",
               nullptr};
  VkVertexInputBindingDescription binding{0, kVertexFloats * 4, VK_VERTEX_INPUT_RATE_VERTEX};
  VkVertexInputAttributeDescription attrs[5] = {{0, 0, VK_FORMAT_R32G32B32_SFLOAT, 0},
                                                {1, 0, VK_FORMAT_R32G32B32_SFLOAT, 12},
                                                {2, 0, VK_FORMAT_R32G32B32_SFLOAT, 24},
                                                {3, 0, VK_FORMAT_R32G32_SFLOAT, 36},
                                                {4, 0, VK_FORMAT_R32G32B32_SFLOAT, 44}};
  VkPipelineVertexInputStateCreateInfo vi{VK_STRUCTURE_TYPE_PIPELINE_VERTEX_INPUT_STATE_CREATE_INFO};
  vi.vertexBindingDescriptionCount = 1;
  vi.pVertexBindingDescriptions = &binding;
  vi.vertexAttributeDescriptionCount = 5;
  vi.pVertexAttributeDescriptions = attrs;
  VkPipelineInputAssemblyStateCreateInfo ia{VK_STRUCTURE_TYPE_PIPELINE_INPUT_ASSEMBLY_STATE_CREATE_INFO};
  ia.topology = VK_PRIMITIVE_TOPOLOGY_TRIANGLE_LIST;
  VkPipelineViewportStateCreateInfo vp{VK_STRUCTURE_TYPE_PIPELINE_VIEWPORT_STATE_CREATE_INFO};
  vp.viewportCount = 1;
  vp.scissorCount = 1;
  VkPipelineRasterizationStateCreateInfo rs{VK_STRUCTURE_TYPE_PIPELINE_RASTERIZATION_STATE_CREATE_INFO};
  rs.polygonMode = VK_POLYGON_MODE_FILL;
  rs.cullMode = VK_CULL_MODE_NONE;  // scanned models are not reliably closed or consistently wound
  rs.frontFace = VK_FRONT_FACE_COUNTER_CLOCKWISE;
  rs.lineWidth = 1.f;
  VkPipelineMultisampleStateCreateInfo ms{VK_STRUCTURE_TYPE_PIPELINE_MULTISAMPLE_STATE_CREATE_INFO};
  ms.rasterizationSamples = VK_SAMPLE_COUNT_1_BIT;
  VkPipelineDepthStencilStateCreateInfo ds{VK_STRUCTURE_TYPE_PIPELINE_DEPTH_STENCIL_STATE_CREATE_INFO};
  ds.depthTestEnable = VK_TRUE;
  ds.depthWriteEnable = VK_TRUE;
  ds.depthCompareOp = VK_COMPARE_OP_LESS;
  VkPipelineColorBlendAttachmentState blend[kColorCount]{};
  for (auto& b : blend)
    b.colorWriteMask = VK_COLOR_COMPONENT_R_BIT | VK_COLOR_COMPONENT_G_BIT | VK_COLOR_COMPONENT_B_BIT |
                       VK_COLOR_COMPONENT_A_BIT;
  VkPipelineColorBlendStateCreateInfo cb{VK_STRUCTURE_TYPE_PIPELINE_COLOR_BLEND_STATE_CREATE_INFO};
  cb.attachmentCount = kColorCount;
  cb.pAttachments = blend;
  VkDynamicState dyn[2] = {VK_DYNAMIC_STATE_VIEWPORT, VK_DYNAMIC_STATE_SCISSOR};
  VkPipelineDynamicStateCreateInfo dy{VK_STRUCTURE_TYPE_PIPELINE_DYNAMIC_STATE_CREATE_INFO};
  dy.dynamicStateCount = 2;
  dy.pDynamicStates = dyn;
  VkGraphicsPipelineCreateInfo gci{VK_STRUCTURE_TYPE_GRAPHICS_PIPELINE_CREATE_INFO};
  gci.stageCount = 2;
  gci.pStages = stages;
  gci.pVertexInputState = &vi;
  gci.pInputAssemblyState = &ia;
  gci.pViewportState = &vp;
  gci.pRasterizationState = &rs;
  gci.pMultisampleState = &ms;
  gci.pDepthStencilState = &ds;
  gci.pColorBlendState = &cb;
  gci.pDynamicState = &dy;
  gci.layout = pipeline_layout_;
  gci.renderPass = render_pass_;
  VK_CHECK(vkCreateGraphicsPipelines(d, VK_NULL_HANDLE, 1, &gci, nullptr, pipeline_.out()));
}

Renderer::Targets& Renderer::targets(int width, int height) {
  auto key = std::make_pair(width, height);
  auto it = targets_.find(key);
  if (it != targets_.end()) return *it->second;
  if (targets_.size() >= 8) targets_.clear();  // bounded cache for callers that render many crop sizes
  auto t = std::make_unique<Targets>(device_, render_pass_, depth_format_, width, height);
  auto& ref = *t;
  targets_.emplace(key, std::move(t));
  return ref;
}

std::shared_ptr<GpuMesh> Renderer::upload(const Mesh& mesh) {
  mesh.validate(mesh.name.empty() ? "mesh" : mesh.name);
  std::shared_ptr<GpuMesh> g(new GpuMesh(device_));
  const size_t n = mesh.positions.size();
  std::vector<float> v(n * kVertexFloats, 0.f);
  for (size_t i = 0; i < n; ++i) {
    float* o = &v[i * kVertexFloats];
    for (int k = 0; k < 3; ++k) o[k] = mesh.positions[i][k];
    for (int k = 0; k < 3; ++k) o[3 + k] = mesh.normals.empty() ? 0.f : mesh.normals[i][k];
    for (int k = 0; k < 3; ++k) o[6 + k] = mesh.colors.empty() ? 1.f : mesh.colors[i][k];
    for (int k = 0; k < 2; ++k) o[9 + k] = mesh.texcoords.empty() ? 0.f : mesh.texcoords[i][k];
    for (int k = 0; k < 3; ++k) o[11 + k] = mesh.correspondence.empty() ? 0.f : mesh.correspondence[i][k];
  }
  g->vertices_ = std::make_unique<vk::Buffer>(device_, v.size() * 4, vk::BufferKind::Vertex);
  g->vertices_->write(v.data(), v.size() * 4);
  g->indices_ = std::make_unique<vk::Buffer>(device_, mesh.indices.size() * 4, vk::BufferKind::Vertex);
  g->indices_->write(mesh.indices.data(), mesh.indices.size() * 4);
  g->index_count_ = uint32_t(mesh.indices.size());
  g->has_corr_ = !mesh.correspondence.empty();
  // u wraps for angular projections: those meshes have u >= 1 only on seam duplicates, and the flag tells
  // the shader; UVW meshes never exceed 1 in u. A mesh whose u stays below 1 is unaffected either way.
  g->wrap_u_ = false;
  for (const auto& c : mesh.correspondence) g->wrap_u_ = g->wrap_u_ || c.x() >= 1.f;
  for (const auto& tex : mesh.textures) {
    auto t = std::make_unique<GpuImage>(device_, tex.cols, tex.rows, VK_FORMAT_R8G8B8A8_UNORM,
                                        VK_IMAGE_USAGE_SAMPLED_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT,
                                        VK_IMAGE_ASPECT_COLOR_BIT);
    cv::Mat c = tex.isContinuous() ? tex : tex.clone();
    t->upload(c.data, c.total() * 4);
    g->textures_.push_back(std::move(t));
  }
  VkDevice d = device_.handle();
  VkDescriptorPoolSize ps{VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER, uint32_t(mesh.parts.size())};
  VkDescriptorPoolCreateInfo pci{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
  pci.maxSets = uint32_t(mesh.parts.size());
  pci.poolSizeCount = 1;
  pci.pPoolSizes = &ps;
  VK_CHECK(vkCreateDescriptorPool(d, &pci, nullptr, g->pool_.out()));
  for (const auto& p : mesh.parts) {
    VkDescriptorSetAllocateInfo ai{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
    ai.descriptorPool = g->pool_;
    ai.descriptorSetCount = 1;
    ai.pSetLayouts = texture_layout_.ptr();
    VkDescriptorSet set = VK_NULL_HANDLE;
    VK_CHECK(vkAllocateDescriptorSets(d, &ai, &set));
    const GpuImage& img = p.texture >= 0 ? *g->textures_[p.texture] : *white_;
    VkDescriptorImageInfo ii{sampler_, img.view(), VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL};
    VkWriteDescriptorSet w{VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
    w.dstSet = set;
    w.descriptorCount = 1;
    w.descriptorType = VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER;
    w.pImageInfo = &ii;
    vkUpdateDescriptorSets(d, 1, &w, 0, nullptr);
    g->parts_.push_back({p.first_index, p.index_count, set, p.texture >= 0});
  }
  return g;
}

Frame Renderer::render(const Camera& cam, const std::vector<Object>& objects, const RenderOptions& opt) {
  if (cam.width <= 0 || cam.height <= 0)
    throw std::runtime_error("render: the camera has an empty image size");
  if (!(cam.near_mm > 0 && cam.far_mm > cam.near_mm))
    throw std::runtime_error("render: need 0 < near < far (got " + std::to_string(cam.near_mm) + ", " +
                             std::to_string(cam.far_mm) + ")");
  if (opt.shading.lights.size() > kMaxLights) throw std::runtime_error("render: at most 8 lights");
  Targets& tg = targets(cam.width, cam.height);
  const uint32_t W = cam.width, H = cam.height, N = W * H;

  FrameShading shading{};
  const Shading& s = opt.shading;
  for (int k = 0; k < 3; ++k) shading.ambient[k] = s.ambient[k];
  shading.params[0] = float(s.lights.size()), shading.params[1] = s.diffuse, shading.params[2] = s.specular;
  shading.params[3] = s.shininess;
  for (size_t i = 0; i < s.lights.size(); ++i)
    for (int k = 0; k < 3; ++k)
      shading.light_pos[i][k] = s.lights[i].position[k], shading.light_color[i][k] = s.lights[i].color[k];
  frame_shading_->write(&shading, sizeof(shading));

  const Eigen::Matrix4d P = cam.clip_from_camera();
  vk::Sequence seq(device_);
  VkCommandBuffer cmd = seq.command_buffer();
  if (queries_) {
    vkCmdResetQueryPool(cmd, queries_, 0, 3);
    vkCmdWriteTimestamp(cmd, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, queries_, 0);
  }
  VkClearValue clears[kColorCount + 1]{};
  clears[kRgb].color = {{s.background.x(), s.background.y(), s.background.z(), 1.f}};
  clears[kColorCount].depthStencil = {1.f, 0};
  VkRenderPassBeginInfo rb{VK_STRUCTURE_TYPE_RENDER_PASS_BEGIN_INFO};
  rb.renderPass = render_pass_;
  rb.framebuffer = tg.framebuffer;
  rb.renderArea = {{0, 0}, {W, H}};
  rb.clearValueCount = kColorCount + 1;
  rb.pClearValues = clears;
  vkCmdBeginRenderPass(cmd, &rb, VK_SUBPASS_CONTENTS_INLINE);
  vkCmdBindPipeline(cmd, VK_PIPELINE_BIND_POINT_GRAPHICS, pipeline_);
  VkViewport viewport{0, 0, float(W), float(H), 0.f, 1.f};
  VkRect2D scissor{{0, 0}, {W, H}};
  vkCmdSetViewport(cmd, 0, 1, &viewport);
  vkCmdSetScissor(cmd, 0, 1, &scissor);
  vkCmdBindDescriptorSets(cmd, VK_PIPELINE_BIND_POINT_GRAPHICS, pipeline_layout_, 0, 1, &frame_set_, 0,
                          nullptr);
  for (const Object& o : objects) {
    if (!o.mesh) throw std::runtime_error("render: an object has no mesh");
    const GpuMesh& g = *o.mesh;
    DrawPush push{};
    Eigen::Matrix4f mv = Eigen::Matrix4f::Identity();
    mv.topLeftCorner<3, 3>() = o.R.cast<float>();
    mv.topRightCorner<3, 1>() = o.t.cast<float>();
    std::memcpy(push.model_view, mv.data(), sizeof(push.model_view));  // Eigen is column-major like GLSL
    push.proj_a[0] = float(P(0, 0)), push.proj_a[1] = float(P(0, 1)), push.proj_a[2] = float(P(0, 2));
    push.proj_a[3] = float(P(1, 1));
    push.proj_b[0] = float(P(1, 2)), push.proj_b[1] = float(P(2, 2)), push.proj_b[2] = float(P(2, 3));
    push.object_id = o.object_id, push.instance_id = o.instance_id;
    const uint32_t base_flags = (g.wrap_u_ ? 2u : 0u) | (g.has_corr_ ? 4u : 0u) | (s.unlit ? 8u : 0u);
    VkDeviceSize zero = 0;
    VkBuffer vb = g.vertices_->handle();
    vkCmdBindVertexBuffers(cmd, 0, 1, &vb, &zero);
    vkCmdBindIndexBuffer(cmd, g.indices_->handle(), 0, VK_INDEX_TYPE_UINT32);
    for (const auto& part : g.parts_) {
      push.flags = base_flags | (part.textured ? 1u : 0u);
      vkCmdPushConstants(cmd, pipeline_layout_, VK_SHADER_STAGE_VERTEX_BIT | VK_SHADER_STAGE_FRAGMENT_BIT, 0,
                         sizeof(push), &push);
      vkCmdBindDescriptorSets(cmd, VK_PIPELINE_BIND_POINT_GRAPHICS, pipeline_layout_, 1, 1, &part.set, 0,
                              nullptr);
      vkCmdDrawIndexed(cmd, part.count, 1, part.first, 0, 0);
    }
  }
  vkCmdEndRenderPass(cmd);
  if (queries_) vkCmdWriteTimestamp(cmd, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, queries_, 1);

  auto copy = [&](int a, VkBuffer dst, uint64_t offset) {
    VkBufferImageCopy c{};
    c.bufferOffset = offset;
    c.imageSubresource = {VK_IMAGE_ASPECT_COLOR_BIT, 0, 0, 1};
    c.imageExtent = {W, H, 1};
    vkCmdCopyImageToBuffer(cmd, tg.color[a]->image(), VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, dst, 1, &c);
  };
  const bool want[kColorCount] = {opt.rgb, opt.depth, opt.ids, opt.uv, opt.xyz};
  for (int a = 0; a < kColorCount; ++a)
    if (want[a]) copy(a, tg.host->handle(), tg.host_offset[a]);
  Frame frame;
  if (opt.tensors) {
    frame.device = DeviceFrame{vk::Tensor(device_, {1, 3, H, W}), vk::Tensor(device_, {1, 1, H, W}),
                               vk::Tensor(device_, {1, 2, H, W}), vk::Tensor(device_, {1, 2, H, W})};
    // Depth is already one float per pixel: straight into the tensor. The others go through `packed`.
    copy(kDepth, frame.device->depth.buffer().handle(), 0);
    copy(kRgb, tg.packed->handle(), 0);
    copy(kIds, tg.packed->handle(), uint64_t(N) * 4);
    copy(kCorr, tg.packed->handle(), uint64_t(N) * 8);
    seq.barrier();
    const auto& unpack = device_.pipeline("render_unpack.comp", 2, sizeof(UnpackPush), {256, 1, 1});
    const uint32_t groups = (N + 255) / 256;
    UnpackPush up{N, 3, 8, 0, 1.f / 255.f};
    seq.dispatch(unpack, {tg.packed.get(), &frame.device->rgb.buffer()}, &up, sizeof(up), groups);
    up = {N, 2, 16, N, 1.f};
    seq.dispatch(unpack, {tg.packed.get(), &frame.device->ids.buffer()}, &up, sizeof(up), groups);
    up = {N, 2, 8, 2 * N, 1.f};
    seq.dispatch(unpack, {tg.packed.get(), &frame.device->uv.buffer()}, &up, sizeof(up), groups);
  }
  if (queries_) vkCmdWriteTimestamp(cmd, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, queries_, 2);
  VkMemoryBarrier hb{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  hb.srcAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT | VK_ACCESS_SHADER_WRITE_BIT;
  hb.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
  vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TRANSFER_BIT | VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT,
                       VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &hb, 0, nullptr, 0, nullptr);
  seq.submit();

  if (queries_) {
    uint64_t ts[3] = {0, 0, 0};
    if (vkGetQueryPoolResults(device_.handle(), queries_, 0, 3, sizeof(ts), ts, 8,
                              VK_QUERY_RESULT_64_BIT | VK_QUERY_RESULT_WAIT_BIT) == VK_SUCCESS) {
      frame.draw_ms = double(ts[1] - ts[0]) * timestamp_ns_ * 1e-6;
      frame.copy_ms = double(ts[2] - ts[1]) * timestamp_ns_ * 1e-6;
    }
  }

  const auto t0 = std::chrono::steady_clock::now();
  uint8_t* base = static_cast<uint8_t*>(tg.host->mapped());
  const int h = int(H), w = int(W);
  if (opt.rgb)
    cv::cvtColor(cv::Mat(h, w, CV_8UC4, base + tg.host_offset[kRgb]), frame.rgb, cv::COLOR_RGBA2RGB);
  if (opt.depth) frame.depth = cv::Mat(h, w, CV_32F, base + tg.host_offset[kDepth]).clone();
  if (opt.ids) {
    cv::Mat ch[2];
    cv::split(cv::Mat(h, w, CV_16UC2, base + tg.host_offset[kIds]), ch);
    frame.object_id = ch[0], frame.instance_id = ch[1];
  }
  if (opt.uv) {
    cv::Mat corr(h, w, CV_8UC4, base + tg.host_offset[kCorr]);
    frame.uv.create(h, w, CV_8UC2);
    frame.w.create(h, w, CV_8UC1);
    const int from_to[] = {0, 0, 1, 1, 2, 2};
    cv::Mat outs[] = {frame.uv, frame.w};
    cv::mixChannels(&corr, 1, outs, 2, from_to, 3);
  }
  if (opt.xyz)
    cv::cvtColor(cv::Mat(h, w, CV_32FC4, base + tg.host_offset[kXyz]), frame.xyz, cv::COLOR_RGBA2RGB);
  frame.host_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return frame;
}

}  // namespace dpod::render
