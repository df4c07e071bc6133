// vectors: reads tests/protocol/vectors.tsv (or $ISAS_VECTORS) into rows of unescaped columns.
#pragma once
#include <string>
#include <vector>

struct VectorRow {
  int line;
  std::string kind;
  std::vector<std::string> cols;  // the columns after kind, unescaped
};

std::vector<VectorRow> load_vectors(std::string *path_used);
std::string unescape(const std::string &s);
