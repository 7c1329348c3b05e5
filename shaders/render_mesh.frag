#version 450
// Renderer fragment stage: one pass writes shading, camera depth, ids, correspondence classes and the exact
// model point. Correspondence classes: floor(c * 256) clamped to 0..255, u wrapped first for the angular
// projections (seam vertices carry u + 1); the CPU table uses the same rule (renderer/correspondence.h).
layout(location = 0) in vec3 v_cam;
layout(location = 1) in vec3 v_normal;
layout(location = 2) in vec3 v_color;
layout(location = 3) in vec2 v_texcoord;
layout(location = 4) in vec3 v_corr;
layout(location = 5) in vec3 v_model;

layout(push_constant) uniform Draw {
  mat4 model_view;
  vec4 proj_a;
  vec4 proj_b;
  uint object_id;
  uint instance_id;
  uint flags;
} d;

// A read-only storage buffer, not a uniform buffer, on purpose: lavapipe (Mesa 22.3) "inlines" uniform-buffer
// values that bound a loop (the light count) by recompiling the shader for every render pass with a single
// draw, which cost about 8 ms and kept about 1.2 MB per one-object render (test Renderer.RepeatedOneObjectRendersKeepMemoryFlat).
layout(std430, set = 0, binding = 0) readonly buffer Frame {
  vec4 ambient;        // rgb
  vec4 params;         // (light count, diffuse, specular, shininess)
  vec4 light_pos[8];   // camera frame, mm
  vec4 light_color[8];
} f;
layout(set = 1, binding = 0) uniform sampler2D base_color;

layout(location = 0) out vec4 out_rgb;
layout(location = 1) out float out_depth;
layout(location = 2) out uvec2 out_ids;
layout(location = 3) out uvec4 out_corr;
layout(location = 4) out vec4 out_xyz;

uint to_class(float c) { return uint(clamp(floor(c * 256.0), 0.0, 255.0)); }

void main() {
  vec3 albedo = v_color;
  if ((d.flags & 1u) != 0u) albedo *= texture(base_color, v_texcoord).rgb;
  vec3 rgb = albedo;
  if ((d.flags & 8u) == 0u) {
    vec3 n = normalize(v_normal);
    vec3 view = normalize(-v_cam);
    if (dot(n, view) < 0.0) n = -n;  // two-sided: scanned models have holes and inconsistent winding
    vec3 lit = f.ambient.rgb * albedo;
    int count = int(f.params.x);
    for (int i = 0; i < count; ++i) {
      vec3 l = normalize(f.light_pos[i].xyz - v_cam);
      float diff = max(dot(n, l), 0.0);
      float spec = diff > 0.0 ? pow(max(dot(reflect(-l, n), view), 0.0), f.params.w) : 0.0;
      lit += f.light_color[i].rgb * (f.params.y * diff * albedo + f.params.z * spec);
    }
    rgb = lit;
  }
  out_rgb = vec4(clamp(rgb, 0.0, 1.0), 1.0);
  out_depth = v_cam.z;
  out_ids = uvec2(d.object_id, d.instance_id);
  if ((d.flags & 4u) != 0u) {
    float u = (d.flags & 2u) != 0u ? fract(v_corr.x) : v_corr.x;
    out_corr = uvec4(to_class(u), to_class(v_corr.y), to_class(v_corr.z), 1u);
  } else {
    out_corr = uvec4(0u);
  }
  out_xyz = vec4(v_model, 1.0);
}
