// vectors.cpp: conformance-vector reader (see vectors.h).
#include "vectors.h"

#include <cstdio>
#include <cstdlib>
#include <fstream>

std::string vec_unescape(const std::string &s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] != '\\' || i + 1 >= s.size()) {
      out += s[i];
      continue;
    }
    char c = s[++i];
    if (c == '\\') out += '\\';
    else if (c == 't') out += '\t';
    else if (c == 'n') out += '\n';
    else if (c == 'r') out += '\r';
    else if (c == 'x' && i + 2 < s.size() + 1) {
      out += (char)std::strtol(s.substr(i + 1, 2).c_str(), nullptr, 16);
      i += 2;
    } else if (c == '*') {
      size_t brace = s.find('{', i);
      size_t end = s.find('}', brace);
      long n = std::strtol(s.substr(i + 1, brace - i - 1).c_str(), nullptr, 10);
      std::string text = s.substr(brace + 1, end - brace - 1);
      for (long k = 0; k < n; ++k) out += text;
      i = end;
    } else {
      out += '\\';
      out += c;
    }
  }
  return out;
}

std::vector<std::vector<std::string>> vec_read(const std::string &name) {
  std::string path = std::string(VECTORS_DIR) + "/" + name;
  std::ifstream f(path);
  if (!f) {
    std::fprintf(stderr, "cannot read %s\n", path.c_str());
    std::exit(2);
  }
  std::vector<std::vector<std::string>> rows;
  std::string line;
  while (std::getline(f, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> cols;
    size_t start = 0, tab;
    while ((tab = line.find('\t', start)) != std::string::npos) {
      cols.push_back(line.substr(start, tab - start));
      start = tab + 1;
    }
    cols.push_back(line.substr(start));
    rows.push_back(cols);
  }
  return rows;
}
