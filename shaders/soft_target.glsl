// Smoothed cross-entropy targets (DPOD's U and V heads, optional): instead of the one-hot label y, a discrete
// Gaussian q(c) proportional to exp(-(c - y)^2 / (2 sigma^2)) over |c - y| <= R = ceil(3 sigma), c - y taken
// modulo C when `circular` (u is an angle: class 255 neighbours class 0), else classes outside [0, C) dropped
// and q renormalised over the rest. A near miss then costs less than a far one, which gives the 256-class
// heads a signal long before they hit the exact class. sigma = 0 is the one-hot label (ONNX's loss).
int soft_radius(float sigma) { return sigma > 0.0 ? int(ceil(3.0 * sigma)) : 0; }

// The class of offset d from y, or -1 when it falls outside [0, C) of a non-circular target.
int soft_class(int y, int d, int C, int circular) {
  int c = y + d;
  if (circular != 0) return ((c % C) + C) % C;
  return c >= 0 && c < C ? c : -1;
}

// The normaliser of q: the sum of the unnormalised weights of the offsets that stay in range.
float soft_norm(int y, int C, float sigma, int circular) {
  int R = min(soft_radius(sigma), (C - 1) / 2);
  float z = 0.0;
  for (int d = -R; d <= R; ++d)
    if (soft_class(y, d, C, circular) >= 0) z += sigma > 0.0 ? exp(-float(d * d) / (2.0 * sigma * sigma)) : 1.0;
  return z;
}

float soft_weight(int d, float sigma) { return sigma > 0.0 ? exp(-float(d * d) / (2.0 * sigma * sigma)) : 1.0; }
