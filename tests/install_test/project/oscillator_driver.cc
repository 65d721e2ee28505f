// The same problem with everything the paper's drivers have: flags, summary.json and the CSVs,
// the closed loop, --verify_starts, --save_model, and evaluation and verification of a saved
// model (--model with --points or --verify_starts).
#include "oscillator.h"
#include "xtfc/cli.h"

int main(int argc, char** argv) { return xtfc::cli::Main<Oscillator>(argc, argv); }
