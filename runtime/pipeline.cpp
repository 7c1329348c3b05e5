#include "runtime/pipeline.h"

#include "runtime/validation.h"

namespace dpod::vk {

ComputePipeline::ComputePipeline(Device& dev, VkPipelineCache cache, const std::string& shader, uint32_t nb,
                                 uint32_t pb, const std::vector<uint32_t>& spec)
    : device(dev), name(shader), bindings(nb), push_bytes(pb), module(dev), set_layout(dev), layout(dev),
      pipeline(dev) {
  if (pb > dev.info().max_push_constants)
    throw Error(shader + ": " + std::to_string(pb) + " bytes of push constants exceed the device's " +
                std::to_string(dev.info().max_push_constants));
  for (size_t i = 0; i < 3 && i < spec.size(); ++i) local_size[i] = spec[i];
  uint32_t invocations = local_size[0] * local_size[1] * local_size[2];
  if (invocations > dev.info().max_workgroup_invocations)
    throw Error(shader + ": workgroup of " + std::to_string(invocations) + " invocations exceeds the device limit");
  VkDevice d = dev.handle();
  {  // a throw below destroys what was made (vk_handle.h)
    auto code = shaders::spirv(shader);
    VkShaderModuleCreateInfo mci{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
    mci.codeSize = code.size() * 4;
    mci.pCode = code.data();
    VK_CHECK(vkCreateShaderModule(d, &mci, nullptr, module.out()));
    name_object(d, VK_OBJECT_TYPE_SHADER_MODULE, reinterpret_cast<uint64_t>(module.get()), shader);

    std::vector<VkDescriptorSetLayoutBinding> b(nb);
    for (uint32_t i = 0; i < nb; ++i) {
      b[i].binding = i;
      b[i].descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
      b[i].descriptorCount = 1;
      b[i].stageFlags = VK_SHADER_STAGE_COMPUTE_BIT;
    }
    VkDescriptorSetLayoutCreateInfo lci{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
    lci.bindingCount = nb;
    lci.pBindings = b.data();
    VK_CHECK(vkCreateDescriptorSetLayout(d, &lci, nullptr, set_layout.out()));

    VkPushConstantRange range{VK_SHADER_STAGE_COMPUTE_BIT, 0, pb};
    VkPipelineLayoutCreateInfo plci{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
    plci.setLayoutCount = 1;
    plci.pSetLayouts = set_layout.ptr();
    plci.pushConstantRangeCount = pb ? 1 : 0;
    plci.pPushConstantRanges = pb ? &range : nullptr;
    VK_CHECK(vkCreatePipelineLayout(d, &plci, nullptr, layout.out()));

    std::vector<VkSpecializationMapEntry> entries(spec.size());
    for (uint32_t i = 0; i < spec.size(); ++i) entries[i] = {i, i * 4, 4};
    VkSpecializationInfo si{static_cast<uint32_t>(entries.size()), entries.data(), spec.size() * 4, spec.data()};
    VkComputePipelineCreateInfo ci{VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO};
    ci.stage.sType = VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO;
    ci.stage.stage = VK_SHADER_STAGE_COMPUTE_BIT;
    ci.stage.module = module;
    ci.stage.pName = "main";
    ci.stage.pSpecializationInfo = spec.empty() ? nullptr : &si;
    ci.layout = layout;
    VK_CHECK(vkCreateComputePipelines(d, cache, 1, &ci, nullptr, pipeline.out()));
    name_object(d, VK_OBJECT_TYPE_PIPELINE, reinterpret_cast<uint64_t>(pipeline.get()), shader);
  }
}

}  // namespace dpod::vk
