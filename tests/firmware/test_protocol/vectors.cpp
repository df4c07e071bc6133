// vectors: see vectors.h. The runner starts in the repository root; parents are tried too.
#include "vectors.h"
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>

std::string unescape(const std::string &s) {
  std::string out;
  for (size_t i = 0; i < s.size(); i++) {
    if (s[i] != '\\' || i + 1 >= s.size()) {
      out += s[i];
      continue;
    }
    char c = s[++i];
    if (c == 'r') out += '\r';
    else if (c == 'n') out += '\n';
    else if (c == 't') out += '\t';
    else if (c == '\\') out += '\\';
    else if (c == 'x' && i + 2 < s.size()) {
      out += (char)std::stoi(s.substr(i + 1, 2), nullptr, 16);
      i += 2;
    } else throw std::runtime_error("bad escape in vectors: " + s);
  }
  return out;
}

std::vector<VectorRow> load_vectors(std::string *path_used) {
  std::vector<std::string> candidates;
  if (const char *env = std::getenv("ISAS_VECTORS")) candidates.push_back(env);
  std::string up;
  for (int depth = 0; depth < 6; depth++, up += "../") candidates.push_back(up + "tests/protocol/vectors.tsv");
  for (const std::string &path : candidates) {
    std::ifstream in(path);
    if (!in) continue;
    std::vector<VectorRow> rows;
    std::string text;
    int n = 0;
    while (std::getline(in, text)) {
      n++;
      if (text.empty() || text[0] == '#') continue;
      VectorRow row{n, "", {}};
      std::istringstream fields(text);
      std::string col;
      bool first = true;
      while (std::getline(fields, col, '\t')) {
        if (first) row.kind = col;
        else row.cols.push_back(unescape(col));
        first = false;
      }
      if (row.cols.size() < 2) throw std::runtime_error("vectors line " + std::to_string(n) + ": too few columns");
      rows.push_back(row);
    }
    if (path_used) *path_used = path;
    return rows;
  }
  throw std::runtime_error("tests/protocol/vectors.tsv not found (set ISAS_VECTORS)");
}
