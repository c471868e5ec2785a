// `gaitflow sync` (filled in by the synchronisation pipeline).
#include "pipelines/cli.hpp"

namespace gaitflow::cli {
void add_sync_commands(CLI::App&, Action&) {}
}  // namespace gaitflow::cli
