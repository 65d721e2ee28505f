// Private: the BLAS and LAPACK routines xtfc calls directly, declared once (Fortran ABI: every
// argument by pointer). CMake links LAPACK::LAPACK, which provides them.
#ifndef XTFC_SRC_LAPACK_H_
#define XTFC_SRC_LAPACK_H_

extern "C" {
// LAPACK: least squares by QR (TRANS = 'N', full-rank overdetermined case).
void dgels_(const char* trans, const int* m, const int* n, const int* nrhs, double* a,
            const int* lda, double* b, const int* ldb, double* work, const int* lwork, int* info);
// BLAS: triangular matrix-vector product and solve; triangular solve with many right-hand sides.
void dtrmv_(const char* uplo, const char* trans, const char* diag, const int* n, const double* a,
            const int* lda, double* x, const int* incx);
void dtrsv_(const char* uplo, const char* trans, const char* diag, const int* n, const double* a,
            const int* lda, double* x, const int* incx);
void dtrsm_(const char* side, const char* uplo, const char* trans, const char* diag, const int* m,
            const int* n, const double* alpha, const double* a, const int* lda, double* b,
            const int* ldb);
// LAPACK: QR of [A; B], A upper triangular, B with an upper trapezoidal top of l rows.
void dtpqrt_(const int* m, const int* n, const int* l, const int* nb, double* a, const int* lda,
             double* b, const int* ldb, double* t, const int* ldt, double* work, int* info);
// LAPACK: real Schur factorisation with optional ordering of the eigenvalues.
void dgees_(const char* jobvs, const char* sort, int (*select)(const double*, const double*),
            const int* n, double* a, const int* lda, int* sdim, double* wr, double* wi, double* vs,
            const int* ldvs, double* work, const int* lwork, int* bwork, int* info);
}

#endif  // XTFC_SRC_LAPACK_H_
