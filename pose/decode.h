// Decoding DPOD's network output into per-instance 2D-3D correspondences: the ID mask is split into
// connected regions per object class (several instances of one object give several regions), and each
// region's pixels are looked up in that class's CorrespondenceTable through their predicted (u, v) classes.
#pragma once
#include <map>
#include <opencv2/core.hpp>
#include <vector>

#include "pose/correspondence_table.h"
#include "pose/ransac_pnp.h"

namespace dpod::pose {

// Tables per object class: the key is the class value in the ID mask (1..255; 0 is background).
using TableSet = std::map<int, CorrespondenceTable>;

struct DecodeOptions {
  int min_region_px = 50;  // smaller regions are noise (or a sliver of an occluded object): skipped
  int connectivity = 8;    // 4 or 8
  // Image pixels per map pixel, when the network's heads run at a lower resolution than the camera K
  // (e.g. 2 for 320x240 maps and a 640x480 K). Map pixel (x, y) covers image pixels whose centre is
  // ((x + 0.5) s - 0.5, (y + 0.5) s - 0.5) + pixel_centre, which is where its correspondence is placed.
  double pixel_scale = 1.0;
  // Image coordinate of a pixel's centre, the convention the maps were rendered / trained with: 0 for
  // OpenCV's (centre of pixel i at i, which K assumes in solvePnP), 0.5 for renderers that cast rays through
  // i + 0.5 (BOP's). A mismatch is a half-pixel bias, about 0.7 mm sideways at 800 mm with LM-O's camera.
  double pixel_centre = 0.0;
};

struct Region {
  int class_id = 0;
  cv::Rect bbox;    // in image (K) pixels, i.e. map pixels times pixel_scale
  int area = 0;     // map pixels in the region
  int dropped = 0;  // region pixels whose (u, v) cell is invalid in the table
  Correspondences correspondences;
};

// mask: CV_8U or CV_32S class ids; u, v: CV_8U class maps of the same size. Regions of classes without a
// table are skipped. Throws std::invalid_argument on mismatched sizes or types.
std::vector<Region> decode_regions(const cv::Mat& mask, const cv::Mat& u, const cv::Mat& v,
                                   const TableSet& tables, const DecodeOptions& options = {});

}  // namespace dpod::pose
