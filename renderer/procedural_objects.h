// The project's own demo objects: four textured meshes built from boxes, cylinders, ellipsoids and an
// extrusion, so that `dpod demo` and its trained model need no file from outside the repository (the LM-O
// models are CC BY-SA and never copied in). `dpod make-objects` writes them to assets/objects/.
//
// What a DPOD network needs from them, and how they provide it:
//  - no rotational symmetry, so ADD applies: every shape is asymmetric, and so is every texture;
//  - every part of the surface looks locally different, so (u, v) can be regressed: the base colour is a
//    smooth multi-colour gradient over the whole object, overlaid with large spots, bands and letter-like
//    strokes placed once (never a periodic pattern, which would be ambiguous);
//  - the four differ in shape and in dominant colour, so the mask head can tell them apart.
// The colour is a function of the 3D point, baked into one atlas texture per object: each surface patch
// gets its own tile, so the mesh stays coarse (1-6k triangles) while the texture keeps sharp markings.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "renderer/model.h"

namespace dpod::render {

struct NamedMesh {
  std::string name;  // "robot", "mug", ...: what the object is, for listings and docs
  Mesh mesh;         // mm, centred at its bounding-box centre; one part with the atlas texture
};

// Builds the four objects (robot, mug, bracket, duck), in obj_id order 1..4. Deterministic: the same
// bytes on every platform with the same float arithmetic (a fixed-seed mt19937 with our own mapping to
// floats; no std::uniform_*_distribution, whose output differs between standard libraries).
std::vector<NamedMesh> build_demo_objects();

// `count` distractors for synthetic training data: random unions of one to three boxes, cylinders and
// ellipsoids, 50-220 mm across, each with its own colours and markings (the demo objects' texturing).
// Rendered as background, they are 3D clutter with the objects' kind of shading, so that shading alone
// does not tell the network "object" (procedural backgrounds are flat). Deterministic for a seed.
std::vector<Mesh> build_distractors(int count, uint32_t seed);

}  // namespace dpod::render
