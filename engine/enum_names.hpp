#pragma once
// One {value, name} table per enum, declared beside the enum (as Ceres' types.cc does), and the
// generic look-ups over it: name_of(), parse_enum() with the one error format of every enum
// option ("--protocol must be fullcycle, subseq, subseq-all or kfold, not 'x'"), and
// enum_choices() for help texts. The CLI builds its options from the same tables
// (pipelines/cli.hpp, add_enum_option). A later entry with a value already named is an accepted
// alias: parse_enum takes it, name_of and the lists never show it.
#include <array>
#include <cstddef>
#include <string>
#include <string_view>

#include "engine/errors.hpp"

namespace gaitflow {

template <class E>
struct EnumName {
  E value;
  const char* name;
};

template <class E, std::size_t N>
using EnumTable = std::array<EnumName<E>, N>;

/// The table's (first) name of `value`; "?" for a value the table lacks.
template <class E, std::size_t N>
constexpr const char* name_of(const EnumTable<E, N>& table, E value) {
  for (const auto& e : table)
    if (e.value == value) return e.name;
  return "?";
}

namespace detail {
template <class E, std::size_t N>
constexpr bool is_alias(const EnumTable<E, N>& table, std::size_t i) {
  for (std::size_t k = 0; k < i; ++k)
    if (table[k].value == table[i].value) return true;
  return false;
}
}  // namespace detail

/// The names joined with `sep` ("cyclic | clamp" for " | ").
template <class E, std::size_t N>
std::string enum_choices(const EnumTable<E, N>& table, const std::string& sep) {
  std::string s;
  for (std::size_t i = 0; i < N; ++i)
    if (!detail::is_alias(table, i)) s += (s.empty() ? "" : sep) + std::string(table[i].name);
  return s;
}

/// "--what must be a, b or c, not 'text'": the one message of an unknown name.
template <class E, std::size_t N>
std::string enum_error(const EnumTable<E, N>& table, const std::string& text, const std::string& what) {
  std::string list;
  std::size_t shown = 0, total = 0;
  for (std::size_t i = 0; i < N; ++i) total += detail::is_alias(table, i) ? 0 : 1;
  for (std::size_t i = 0; i < N; ++i) {
    if (detail::is_alias(table, i)) continue;
    ++shown;
    list += std::string(shown == 1 ? "" : shown == total ? " or " : ", ") + table[i].name;
  }
  return what + " must be " + list + ", not '" + text + "'";
}

/// The value named `text`; throws UsageError(enum_error(...)) for any other text.
template <class E, std::size_t N>
E parse_enum(const EnumTable<E, N>& table, std::string_view text, const std::string& what) {
  for (const auto& e : table)
    if (text == e.name) return e.value;
  throw UsageError(enum_error(table, std::string(text), what));
}

}  // namespace gaitflow
