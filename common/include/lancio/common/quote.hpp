#pragma once
// Quoting what a user gave (a CSV field, a flag's value, a config key) in an error message: short, printable,
// never the whole of a 10 MB field. Every error that echoes user text goes through quote_user_text().
// Not for the loop (allocates).
#include <cstddef>
#include <cstdio>
#include <string>
#include <string_view>

namespace lancio {

inline constexpr std::size_t kQuotedChars = 40;  // what an error quotes of a user's text at most

// 'text' in single quotes; bytes that are not printable ASCII as \xNN; beyond max_chars the text is cut and
// the quote says how long it was: 'abcdef...' (10485760 bytes).
inline std::string quote_user_text(std::string_view text, std::size_t max_chars = kQuotedChars) {
  std::string out = "'";
  const std::size_t n = text.size() < max_chars ? text.size() : max_chars;
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c >= 0x20 && c < 0x7f && c != '\\') {
      out += static_cast<char>(c);
    } else {
      char esc[8];
      std::snprintf(esc, sizeof esc, "\\x%02x", c);
      out += esc;
    }
  }
  if (n < text.size()) {
    out += "...' (";
    out += std::to_string(text.size());
    out += " bytes)";
  } else {
    out += '\'';
  }
  return out;
}

}  // namespace lancio
