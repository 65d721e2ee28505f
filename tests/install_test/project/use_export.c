/* The user's program around an exported controller: supplies B(x) and prints V and u at one
 * state, which install_test compares with the driver's own evaluation of the same model. */
#include <stdio.h>

#include "xtfc.h"

void xtfc_input_matrix(const double x[2], double b[2]) {
  b[0] = 0.0;
  b[1] = 1.0 + x[0] * x[0];
}
void xtfc_input_matrixf(const float x[2], float b[2]) {
  b[0] = 0.0f;
  b[1] = 1.0f + x[0] * x[0];
}

int main(void) {
  const double x[2] = {0.5, -0.25};
  const float xf[2] = {0.5f, -0.25f};
  double u[1], v;
  float uf[1], vf;
  const int outside = xtfc_policy(x, u, &v) + xtfc_policyf(xf, uf, &vf);
  printf("V=%.4f u=%.4f Vf=%.4f uf=%.4f outside=%d\n", v, u[0], vf, uf[0], outside);
  return 0;
}
