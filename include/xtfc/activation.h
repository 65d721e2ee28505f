// Activation functions of the X-TFC hidden layer.
//
// The paper (Sec. II-C) uses the swish family, sigma(z) = z * sigmoid(s z), after Dung et al.;
// tanh(s z) is offered as the classical ELM alternative. Both are templated on the scalar type so
// that ceres::Jet flows through them: the autodiff residual differentiates sigma itself, while the
// structured residual uses the closed-form derivative below; a test checks the two agree.
//
//   double y = xtfc::ActivationValue(xtfc::Activation::kSwish, 1.0, 0.3);
//   double dy = xtfc::ActivationDerivative(xtfc::Activation::kSwish, 1.0, 0.3);

#ifndef XTFC_ACTIVATION_H_
#define XTFC_ACTIVATION_H_

#include <cmath>
#include <string>

namespace xtfc {

enum class Activation {
  kSwish,  // z * sigmoid(s z)
  kTanh,   // tanh(s z)
};

// "swish" or "tanh" (case-insensitive). Returns false for anything else.
bool StringToActivation(std::string value, Activation* activation);
const char* ActivationToString(Activation activation);

// sigma(z) for slope s.
template <typename T>
T ActivationValue(Activation activation, double slope, const T& z) {
  using std::exp;
  using std::tanh;
  if (activation == Activation::kTanh) return tanh(slope * z);
  return z / (1.0 + exp(-slope * z));
}

// d sigma / dz for slope s. Templated too, so Jets give the second derivative where the
// closed-loop linearisation at the origin needs it.
template <typename T>
T ActivationDerivative(Activation activation, double slope, const T& z) {
  using std::exp;
  using std::tanh;
  if (activation == Activation::kTanh) {
    const T t = tanh(slope * z);
    return slope * (1.0 - t * t);
  }
  const T sig = 1.0 / (1.0 + exp(-slope * z));
  return sig * (1.0 + slope * z * (1.0 - sig));
}

// d^2 sigma / dz^2 for slope s: the curvature the Hessian origin constraint subtracts.
template <typename T>
T ActivationSecondDerivative(Activation activation, double slope, const T& z) {
  using std::exp;
  using std::tanh;
  if (activation == Activation::kTanh) {
    const T t = tanh(slope * z);
    return -2.0 * slope * slope * t * (1.0 - t * t);
  }
  // With g = sigmoid(s z): sigma'' = s g (1 - g) (2 + s z (1 - 2 g)).
  const T sig = 1.0 / (1.0 + exp(-slope * z));
  return slope * sig * (1.0 - sig) * (2.0 + slope * z * (1.0 - 2.0 * sig));
}

}  // namespace xtfc

#endif  // XTFC_ACTIVATION_H_
