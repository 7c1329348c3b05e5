#version 450
// Renderer vertex stage: model (mm) -> camera (mm) with the pose, then the OpenCV pinhole camera as a Vulkan
// clip transform (see renderer.cpp, Camera::clip_from_camera): w_clip = z_cam, so x/w lands exactly on the
// pixel cv::projectPoints gives.
layout(location = 0) in vec3 in_position;
layout(location = 1) in vec3 in_normal;
layout(location = 2) in vec3 in_color;
layout(location = 3) in vec2 in_texcoord;
layout(location = 4) in vec3 in_corr;

layout(push_constant) uniform Draw {
  mat4 model_view;  // camera from model, column-major; rigid
  vec4 proj_a;      // (fx', skew', cx', fy')
  vec4 proj_b;      // (cy', z scale, z offset, unused)
  uint object_id;
  uint instance_id;
  uint flags;       // 1: textured, 2: wrap u, 4: has correspondence, 8: unlit
} d;

layout(location = 0) out vec3 v_cam;
layout(location = 1) out vec3 v_normal;
layout(location = 2) out vec3 v_color;
layout(location = 3) out vec2 v_texcoord;
layout(location = 4) out vec3 v_corr;
layout(location = 5) out vec3 v_model;

void main() {
  vec4 cam = d.model_view * vec4(in_position, 1.0);
  v_cam = cam.xyz;
  v_normal = mat3(d.model_view) * in_normal;
  v_color = in_color;
  v_texcoord = in_texcoord;
  v_corr = in_corr;
  v_model = in_position;
  gl_Position = vec4(d.proj_a.x * cam.x + d.proj_a.y * cam.y + d.proj_a.z * cam.z,
                     d.proj_a.w * cam.y + d.proj_b.x * cam.z,
                     d.proj_b.y * cam.z + d.proj_b.z,
                     cam.z);
}
