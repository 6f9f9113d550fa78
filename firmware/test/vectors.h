// vectors.h: reader of protocol/vectors/*.tsv (escaping of
// protocol/vectors/README.md), shared by the native tests and the fuzzer.
#pragma once
#include <string>
#include <vector>

#ifndef VECTORS_DIR
#error "VECTORS_DIR must be defined (path of protocol/vectors)"
#endif

// Undoes \\ \t \n \r \xHH and \*N{text}.
std::string vec_unescape(const std::string &s);
// Non-comment, non-blank rows split at TABs. Fails the process if the file
// cannot be read (the vectors are part of the repository).
std::vector<std::vector<std::string>> vec_read(const std::string &name);
