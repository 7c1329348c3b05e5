// The renderer's maps of a scene given on the command line, through renderer/ directly (not the public
// API), as raw bytes: what the Python test compares `dpod.Renderer.render` with, byte for byte.
// Usage: render_maps OUT W H fx fy cx cy [MODEL OBJECT_ID r00 r01 ... r22 t0 t1 t2]...
// OUT gets rgb (H W 3 u8), depth (H W f32), object_id (H W u16), instance_id (H W u16), uv (H W 2 u8) and
// xyz (H W 3 f32), one after the other. Object k gets instance id k + 1, as in dpod.Renderer.render.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>

#include "renderer/correspondence.h"
#include "renderer/renderer.h"

using namespace dpod;

int main(int argc, char** argv) {
  if (argc < 8 || (argc - 8) % 14 != 0) {
    std::cerr << "usage: render_maps OUT W H fx fy cx cy [MODEL OBJECT_ID r00..r22 t0 t1 t2]...\n";
    return 2;
  }
  try {
    const int W = std::atoi(argv[2]), H = std::atoi(argv[3]);
    Eigen::Matrix3d K;
    K << std::atof(argv[4]), 0, std::atof(argv[6]), 0, std::atof(argv[5]), std::atof(argv[7]), 0, 0, 1;
    vk::Device dev;
    render::Renderer renderer(dev);
    std::vector<render::Object> objects;
    for (int a = 8, k = 0; a < argc; a += 14, ++k) {
      const render::Mesh mesh = render::load_model(argv[a]);
      render::Object o;
      o.mesh = renderer.upload(render::make_correspondence_model(mesh, render::Projection::Auto).mesh);
      for (int i = 0; i < 9; ++i) o.R(i / 3, i % 3) = std::atof(argv[a + 2 + i]);
      for (int i = 0; i < 3; ++i) o.t(i) = std::atof(argv[a + 11 + i]);
      o.object_id = uint16_t(std::atoi(argv[a + 1])), o.instance_id = uint16_t(k + 1);
      objects.push_back(o);
    }
    render::RenderOptions options;
    options.xyz = true;
    const render::Frame f = renderer.render(render::Camera::from_K(K, W, H), objects, options);
    std::ofstream out(argv[1], std::ios::binary);
    for (const cv::Mat* m : {&f.rgb, &f.depth, &f.object_id, &f.instance_id, &f.uv, &f.xyz})
      for (int y = 0; y < m->rows; ++y)
        out.write(reinterpret_cast<const char*>(m->ptr(y)), std::streamsize(m->cols * m->elemSize()));
    if (!out) throw std::runtime_error(std::string("cannot write ") + argv[1]);
  } catch (const std::exception& e) {
    std::cerr << "render_maps: " << e.what() << "\n";
    return 1;
  }
}
