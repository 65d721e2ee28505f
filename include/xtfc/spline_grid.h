// A tensor-product grid of uniform cubic B-splines over a box: the spline basis of the value
// model (value_model.h, ValueModelOptions::basis).
//
// Along axis i the box [lower_i, upper_i] is cut into cells_i cells of width h_i, which carry
// cells_i + 3 cubic B-splines; coefficient (k_0, ..., k_{n-1}) is number
// sum_i k_i * stride_i, the last axis fastest. In cell c, with s = (x_i - lower_i) / h_i - c in
// [0, 1), the four splines that do not vanish are numbers c .. c + 3:
//
//   (1 - s)^3 / 6,  (3 s^3 - 6 s^2 + 4) / 6,  (-3 s^3 + 3 s^2 + 3 s + 1) / 6,  s^3 / 6.
//
// Their sum is twice continuously differentiable. Outside the box x takes the boundary cell's
// polynomials (s beyond [0, 1)): the fit extrapolates smoothly instead of falling to zero. A
// point touches 4^n coefficients, so the HJB's Jacobian is sparse, and the basis is for few
// states (kMaxSplineStates).
//
//   xtfc::SplineGrid grid(lower, upper, cells);
//   grid.ForEachLocal(x, [&](int index, double value, const double* gradient) { ... });

#ifndef XTFC_SPLINE_GRID_H_
#define XTFC_SPLINE_GRID_H_

#include <algorithm>
#include <cmath>
#include <string>

#include "Eigen/Core"
#include "glog/logging.h"

namespace xtfc {

// 4^n coefficients per point: 256 at four states.
constexpr int kMaxSplineStates = 4;
// A grid's largest number of coefficients, each a column of the spline solve's sparse problem.
constexpr double kMaxSplineCoefficients = 2e6;

class SplineGrid {
 public:
  SplineGrid() = default;
  // lower < upper and cells >= 1 on every axis (checked).
  SplineGrid(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
             const Eigen::VectorXi& cells);

  // The cells along each axis for a width of about spacing * scale_i, at least one.
  static Eigen::VectorXi CellsFor(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                                  const Eigen::VectorXd& scale, double spacing);
  // prod (cells_i + 3), as a double so that a grid too large for an int can be refused.
  static double CountCoefficients(const Eigen::VectorXi& cells);

  int num_states() const { return static_cast<int>(lower_.size()); }
  int num_coefficients() const { return num_coefficients_; }
  const Eigen::VectorXd& lower() const { return lower_; }
  const Eigen::VectorXd& upper() const { return upper_; }
  const Eigen::VectorXi& cells() const { return cells_; }
  double width(int i) const { return width_[i]; }
  // The cell of x_i along axis i (clamped to the box's cells).
  int Cell(int i, double x) const {
    const double t = std::floor((x - lower_[i]) / width_[i]);
    if (!(t >= 0)) return 0;  // also NaN: the polynomials then carry the NaN on
    return t >= cells_[i] ? cells_[i] - 1 : static_cast<int>(t);
  }

  // The four splines of axis i at x (T may be a Jet) in the cell that holds x's scalar part:
  // values b, and unless null their first and second derivatives. Returns the cell.
  template <typename T>
  int Axis(int i, const T& x, double scalar, T b[4], T* db, T* d2b) const {
    const int c = Cell(i, scalar);
    const T s = (x - lower_[i]) / width_[i] - double(c);
    const T r = 1.0 - s;
    const T s2 = s * s;
    b[0] = r * r * r / 6.0;
    b[1] = (3.0 * s2 * s - 6.0 * s2 + 4.0) / 6.0;
    b[2] = (-3.0 * s2 * s + 3.0 * s2 + 3.0 * s + 1.0) / 6.0;
    b[3] = s2 * s / 6.0;
    const double h = width_[i];
    if (db != nullptr) {
      db[0] = -0.5 * r * r / h;
      db[1] = (1.5 * s2 - 2.0 * s) / h;
      db[2] = (-1.5 * s2 + s + 0.5) / h;
      db[3] = 0.5 * s2 / h;
    }
    if (d2b != nullptr) {
      const double h2 = h * h;
      d2b[0] = r / h2;
      d2b[1] = (3.0 * s - 2.0) / h2;
      d2b[2] = (1.0 - 3.0 * s) / h2;
      d2b[3] = s / h2;
    }
    return c;
  }

  // Calls f(index, value, gradient) for each of the 4^n coefficients whose spline does not
  // vanish at x (gradient: n values, d/dx of that tensor-product spline).
  template <typename T, typename F>
  void ForEachLocal(const T* x, const double* scalar, F&& f) const {
    const int n = num_states();
    T b[kMaxSplineStates][4], db[kMaxSplineStates][4];
    int first[kMaxSplineStates];
    for (int i = 0; i < n; ++i) first[i] = Axis<T>(i, x[i], scalar[i], b[i], db[i], nullptr);
    T gradient[kMaxSplineStates];
    const int combos = 1 << (2 * n);
    for (int combo = 0; combo < combos; ++combo) {
      int k[kMaxSplineStates];
      const int index = LocalIndex(combo, first, k);
      T value = b[0][k[0]];
      for (int i = 1; i < n; ++i) value *= b[i][k[i]];
      for (int a = 0; a < n; ++a) {
        T g = a == 0 ? db[0][k[0]] : b[0][k[0]];
        for (int i = 1; i < n; ++i) g *= i == a ? db[i][k[i]] : b[i][k[i]];
        gradient[a] = g;
      }
      f(index, value, static_cast<const T*>(gradient));
    }
  }

  // The same at a double x with each spline's Hessian too (n x n, row-major), for the origin's
  // Taylor terms.
  template <typename F>
  void ForEachLocalWithHessian(const double* x, F&& f) const;

  bool operator==(const SplineGrid& other) const {
    return lower_ == other.lower_ && upper_ == other.upper_ && cells_ == other.cells_;
  }

 private:
  // The combo-th of the 4^n splines around the cells first[i]: its offsets k[i] in 0..3 (two
  // bits per axis, the last axis lowest) and its coefficient's number.
  int LocalIndex(int combo, const int* first, int* k) const {
    const int n = num_states();
    int index = 0;
    for (int i = 0; i < n; ++i) {
      k[i] = (combo >> (2 * (n - 1 - i))) & 3;
      index += (first[i] + k[i]) * stride_[i];
    }
    return index;
  }

  Eigen::VectorXd lower_;
  Eigen::VectorXd upper_;
  Eigen::VectorXi cells_;
  Eigen::VectorXd width_;
  Eigen::VectorXi stride_;
  int num_coefficients_ = 0;
};

template <typename F>
void SplineGrid::ForEachLocalWithHessian(const double* x, F&& f) const {
  const int n = num_states();
  double b[kMaxSplineStates][3][4];
  int first[kMaxSplineStates];
  for (int i = 0; i < n; ++i) first[i] = Axis(i, x[i], x[i], b[i][0], b[i][1], b[i][2]);
  double gradient[kMaxSplineStates];
  double hessian[kMaxSplineStates * kMaxSplineStates];
  const int combos = 1 << (2 * n);
  for (int combo = 0; combo < combos; ++combo) {
    int k[kMaxSplineStates];
    const int index = LocalIndex(combo, first, k);
    // Derivative orders along each axis: the product's factor from axis i is b[i][order_i].
    auto product = [&](int a, int c) {
      double p = 1;
      for (int i = 0; i < n; ++i) p *= b[i][(i == a) + (i == c)][k[i]];
      return p;
    };
    for (int a = 0; a < n; ++a) {
      gradient[a] = product(a, -1);
      for (int c = 0; c < n; ++c) hessian[a * n + c] = product(a, c);
    }
    f(index, product(-1, -1), static_cast<const double*>(gradient),
      static_cast<const double*>(hessian));
  }
}

}  // namespace xtfc

#endif  // XTFC_SPLINE_GRID_H_
