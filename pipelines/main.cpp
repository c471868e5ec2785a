#include "pipelines/cli.hpp"

int main(int argc, char** argv) { return gaitflow::cli::main(argc, argv); }
