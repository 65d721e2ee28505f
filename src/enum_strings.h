// Private: the string <-> enum tables behind the public StringTo... functions.
#ifndef XTFC_SRC_ENUM_STRINGS_H_
#define XTFC_SRC_ENUM_STRINGS_H_

#include <algorithm>
#include <cctype>
#include <string>
#include <utility>

namespace xtfc::internal {

// Looks value up, case-insensitively, in a table of {name, enum} pairs.
template <typename Enum, size_t kSize>
bool LookUp(std::string value, const std::pair<const char*, Enum> (&table)[kSize], Enum* out) {
  std::transform(value.begin(), value.end(), value.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  for (const auto& entry : table) {
    if (value == entry.first) {
      *out = entry.second;
      return true;
    }
  }
  return false;
}

template <typename Enum, size_t kSize>
const char* NameOf(Enum value, const std::pair<const char*, Enum> (&table)[kSize]) {
  for (const auto& entry : table) {
    if (entry.second == value) return entry.first;
  }
  return "unknown";
}

}  // namespace xtfc::internal

#endif  // XTFC_SRC_ENUM_STRINGS_H_
