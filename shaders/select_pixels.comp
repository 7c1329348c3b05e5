#version 450
// Object-pixel selection for the U/V heads in training: the flat indices (n * P + p) of the pixels whose
// u label counts (!= ignore, in [0, C)), in raster order, at most M of them, spread evenly over the ranks
// when there are more (rank r is kept when floor((r + 1) M / T) > floor(r M / T), and goes to that slot).
// Unused slots get index -1 and the ignore label. Also gathers the u and v labels of the selected pixels.
// One workgroup: each lane owns a contiguous chunk, so ranks (and the result) are deterministic.
layout(local_size_x_id = 0, local_size_y_id = 1, local_size_z_id = 2) in;
layout(std430, binding = 0) readonly buffer LabelsU { int lu[]; };
layout(std430, binding = 1) readonly buffer LabelsV { int lv[]; };
layout(std430, binding = 2) writeonly buffer Index { int idx[]; };
layout(std430, binding = 3) writeonly buffer OutU { int ou[]; };
layout(std430, binding = 4) writeonly buffer OutV { int ov[]; };
layout(push_constant) uniform Params { int total, M, C, ignore; } p;

const int kMaxLocal = 256;
shared int part[kMaxLocal];
shared int counted_total;

bool counts(int y) { return y != p.ignore && y >= 0 && y < p.C; }

// The slot of rank r: monotonic in r (one positive float scale, truncated), so kept ranks get distinct slots.
int slot_of(int r, int T) { return T <= p.M ? r : int(float(r) * (float(p.M) / float(T))); }

void main() {
  int lane = int(gl_LocalInvocationID.x), L = int(gl_WorkGroupSize.x);
  for (int j = lane; j < p.M; j += L) {
    idx[j] = -1;
    ou[j] = p.ignore;
    ov[j] = p.ignore;
  }
  int chunk = (p.total + L - 1) / L;
  int b = min(lane * chunk, p.total), e = min(b + chunk, p.total);
  int c = 0;
  for (int i = b; i < e; ++i) c += counts(lu[i]) ? 1 : 0;
  part[lane] = c;
  memoryBarrierBuffer();
  barrier();
  if (lane == 0) {  // exclusive prefix sum over the lanes' counts
    int s = 0;
    for (int k = 0; k < L; ++k) {
      int t = part[k];
      part[k] = s;
      s += t;
    }
    counted_total = s;
  }
  barrier();
  int T = counted_total, r = part[lane];
  for (int i = b; i < e; ++i) {
    if (!counts(lu[i])) continue;
    int s = slot_of(r, T);
    if (slot_of(r + 1, T) > s && s < p.M) {
      idx[s] = i;
      ou[s] = lu[i];
      ov[s] = lv[i];
    }
    ++r;
  }
}
