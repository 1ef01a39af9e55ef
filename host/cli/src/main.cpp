// lancio — the workstation CLI. See host/cli/include/lancio/host/cli.hpp for the exit codes.
#include <iostream>

#include "lancio/host/cli.hpp"

int main(int argc, char** argv) {
  return lancio::host::exit_status(lancio::host::cli_main(argc, argv, std::cout, std::cerr));
}
