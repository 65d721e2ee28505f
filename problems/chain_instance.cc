// One chain length's driver, K = XTFC_CHAIN_OSCILLATORS (set by CMake): the lengths compile in
// parallel rather than in one translation unit.
#define XTFC_CHAIN_DEFINE_MAIN
#include "problems/chain_driver.h"

#ifndef XTFC_CHAIN_OSCILLATORS
#error "XTFC_CHAIN_OSCILLATORS (the chain length) must be defined"
#endif

namespace xtfc::cli {
template int ChainMain<XTFC_CHAIN_OSCILLATORS>(int argc, char** argv);
}  // namespace xtfc::cli
