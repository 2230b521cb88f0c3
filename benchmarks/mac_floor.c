/* The arithmetic floor of the generated products: the best rate of a dense-times-sparse product
 * Z = X Y (X dense ROWS x K in L1, Y a K x K pattern with half its entries) with everything in
 * its favour: dimensions known at compile time, each block of 16 result rows summed in registers
 * over the entries of Y's column (no load or store of Z per entry), in CasADi's order of additions.
 * Usage: mac_floor; prints "ns_per_mac <t>" (best of 7 passes).  Compiled and run by
 * benchmarks/bench_codegen.py with the flags of the generated code: a controller with P
 * multiply-adds in its products cannot be faster than P times this, whatever the code generator. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define ROWS 48
#define K 49

static int colind[K + 1], row[K * K];

static void product(const double* x, const double* y, double* z) {
  int j, kk, i, l;
  double acc[16];
  for (j = 0; j < K; ++j) {
    for (i = 0; i < ROWS; i += 16) {
      for (l = 0; l < 16; ++l) acc[l] = 0;
      for (kk = colind[j]; kk < colind[j + 1]; ++kk) {
        const double* xc = x + row[kk] * ROWS + i;
        double yk = y[kk];
        for (l = 0; l < 16; ++l) acc[l] += xc[l] * yk;
      }
      for (l = 0; l < 16; ++l) z[j * ROWS + i + l] = acc[l];
    }
  }
}

int main(void) {
  int nnz = 0, j, k, r, rep;
  double *x = malloc(sizeof(double) * ROWS * K), *y = malloc(sizeof(double) * K * K);
  double *z = malloc(sizeof(double) * ROWS * K), best = 1e30, check = 0;
  if (!x || !y || !z) return 1;
  srand(1);
  colind[0] = 0;
  for (j = 0; j < K; ++j) {
    for (k = 0; k < K; ++k)
      if (rand() % 2 == 0) row[nnz++] = k;
    colind[j + 1] = nnz;
  }
  for (k = 0; k < ROWS * K; ++k) x[k] = 0.5 + rand() / (double)RAND_MAX;
  for (k = 0; k < nnz; ++k) y[k] = 0.5 + rand() / (double)RAND_MAX;
  for (r = 0; r < 7; ++r) {
    struct timespec a, b;
    const int reps = 4000;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (rep = 0; rep < reps; ++rep) {
      product(x, y, z);
      x[rep % (ROWS * K)] = z[rep % (ROWS * K)] * 1e-3 + 0.5; /* the next pass depends on this one */
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    double t = ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / reps;
    if (t < best) best = t;
  }
  for (k = 0; k < ROWS * K; ++k) check += z[k];
  printf("ns_per_mac %.5f\nmacs_per_pass %d\nchecksum %g\n", best / ((double)nnz * ROWS), nnz * ROWS, check);
  free(x);
  free(y);
  free(z);
  return 0;
}
