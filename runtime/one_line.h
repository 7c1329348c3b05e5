// Error messages carry text from the files they refuse (tensor names, a parser's own messages); a refusal must
// still be one printable line (tests/fuzz checks it).
#pragma once

#include <string>

namespace dpod {

// Line breaks become "; ", other control characters '?', trailing breaks go; at most `max` characters.
inline std::string one_line(const std::string& text, size_t max = 600) {
  std::string out;
  out.reserve(text.size());
  for (size_t i = 0; i < text.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    if (c == '\n' || c == '\r') {
      while (i + 1 < text.size() && (text[i + 1] == '\n' || text[i + 1] == '\r')) ++i;
      if (i + 1 < text.size()) out += "; ";
    } else {
      out += (c < 32 || c == 127) ? '?' : static_cast<char>(c);
    }
  }
  return out.size() > max ? out.substr(0, max) + "..." : out;
}

}  // namespace dpod
