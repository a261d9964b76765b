#include "common.hpp"

#include <charconv>
#include <cmath>
#include <cstdarg>
#include <cstdio>

namespace coopctrl
{
  std::string format(const char * pattern, ...)
  {
    char buffer[1024];
    va_list args;
    va_start(args, pattern);
    std::vsnprintf(buffer, sizeof(buffer), pattern, args);
    va_end(args);
    return std::string(buffer);
  }

  std::string vector_text(const double * x, int n, const char * pattern)
  {
    std::string text = "[";
    for (int i = 0; i < n; ++i)
    {
      text += format(pattern, x[i]);
      if (i + 1 < n)
        text += ", ";
    }
    return text + "]";
  }

  std::string rounded_text(const double * x, int n)
  {
    std::string text = "[";
    for (int i = 0; i < n; ++i)
    {
      char buffer[64];
      const double value = std::round(x[i] * 1e6) / 1e6 + 0.0; // + 0.0: no "-0"
      const std::to_chars_result done = std::to_chars(buffer, buffer + sizeof(buffer), value);
      std::string number(buffer, done.ptr);
      if (number.find_first_of(".en") == std::string::npos)
        number += ".0";
      text += number + (i + 1 < n ? ", " : "");
    }
    return text + "]";
  }
} // namespace coopctrl
