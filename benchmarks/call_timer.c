/* Microseconds per call of one CasADi-generated function, timed in C: FN(arg, res, iw, w, 0) with
 * the work arrays FN_work asks for, allocated once, and inputs of a fixed pattern.  Prints
 * "us_per_call <t>" (the best of 7 batches of about 50 ms each) and a checksum of the outputs.
 * benchmarks/bench_export.py compiles it with -DFN=<name> -DHEADER='"<name>.h"' beside <name>.c. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include HEADER

#define CAT(a, b) a##b
#define XCAT(a, b) CAT(a, b)

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* CasADi's compact sparsity: {nrow, ncol, 1} for a dense matrix, else {nrow, ncol, colind..., row...} */
static casadi_int nnz(const casadi_int* sp) { return sp[2] ? sp[0] * sp[1] : sp[2 + sp[1]]; }

int main(void) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, i, k, n, calls = 1, batch;
  casadi_int n_in = XCAT(FN, _n_in)(), n_out = XCAT(FN, _n_out)();
  const casadi_real** arg;
  casadi_real **res, *w;
  casadi_int* iw;
  double best = 1e30, check = 0, t0;
  XCAT(FN, _work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
  arg = malloc(sizeof(casadi_real*) * (size_t)(sz_arg + 1));
  res = malloc(sizeof(casadi_real*) * (size_t)(sz_res + 1));
  iw = malloc(sizeof(casadi_int) * (size_t)(sz_iw + 1));
  w = malloc(sizeof(casadi_real) * (size_t)(sz_w + 1));
  if (!arg || !res || !iw || !w) return 1;
  for (i = 0; i < n_in; ++i) {
    casadi_real* a;
    n = nnz(XCAT(FN, _sparsity_in)(i));
    a = malloc(sizeof(casadi_real) * (size_t)(n + 1));
    if (!a) return 1;
    for (k = 0; k < n; ++k) a[k] = 0.5 + (double)((7 * k + 3 * i) % 97) / 97.0;
    arg[i] = a;
  }
  for (i = 0; i < n_out; ++i) {
    res[i] = malloc(sizeof(casadi_real) * (size_t)(nnz(XCAT(FN, _sparsity_out)(i)) + 1));
    if (!res[i]) return 1;
  }
  XCAT(FN, _incref)();
  for (;;) { /* calls per batch: about 50 ms */
    t0 = now();
    for (k = 0; k < calls; ++k) FN(arg, res, iw, w, 0);
    if (now() - t0 > 0.05 || calls > (1 << 22)) break;
    calls *= 2;
  }
  for (batch = 0; batch < 7; ++batch) {
    t0 = now();
    for (k = 0; k < calls; ++k) FN(arg, res, iw, w, 0);
    t0 = (now() - t0) / (double)calls;
    if (t0 < best) best = t0;
  }
  for (i = 0; i < n_out; ++i)
    for (k = 0, n = nnz(XCAT(FN, _sparsity_out)(i)); k < n; ++k) check += res[i][k];
  printf("us_per_call %.4f\ncalls_per_batch %ld\nchecksum %.17g\n", best * 1e6, (long)calls, check);
  XCAT(FN, _decref)();
  return 0;
}
