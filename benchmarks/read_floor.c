/* The floor of a linear controller call: read every input entry once and multiply-add it with a
 * gain of its own (a constant table as large as the inputs, the structure of sum_k W[k,n] theta[k,n]),
 * in a loop with eight independent sums that the compiler vectorises.  Usage: read_floor N_ENTRIES;
 * prints "us_per_pass <t>".  Compiled and run by benchmarks/bench_codegen.py with the flags of the
 * generated code: a law that reads its inputs once and weighs each of them cannot be faster. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

int main(int argc, char** argv) {
  int n = argc > 1 ? atoi(argv[1]) : 0;
  if (n < 8) {
    fprintf(stderr, "usage: read_floor N_ENTRIES (>= 8)\n");
    return 2;
  }
  double* x = malloc(sizeof(double) * (size_t)n);
  double* g = malloc(sizeof(double) * (size_t)n);
  if (!x || !g) return 1;
  for (int i = 0; i < n; i++) {
    x[i] = rand() / (double)RAND_MAX;
    g[i] = 1.0 / (i + 1);
  }
  double best = 1e30, acc = 0.0;
  for (int r = 0; r < 7; r++) {
    struct timespec a, b;
    int reps = 20000;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (int k = 0; k < reps; k++) {
      double s0 = 0, s1 = 0, s2 = 0, s3 = 0, s4 = 0, s5 = 0, s6 = 0, s7 = 0;
      for (int i = 0; i + 8 <= n; i += 8) {
        const double* c = g + i;
        s0 += x[i] * c[0];
        s1 += x[i + 1] * c[1];
        s2 += x[i + 2] * c[2];
        s3 += x[i + 3] * c[3];
        s4 += x[i + 4] * c[4];
        s5 += x[i + 5] * c[5];
        s6 += x[i + 6] * c[6];
        s7 += x[i + 7] * c[7];
      }
      acc += s0 + s1 + s2 + s3 + s4 + s5 + s6 + s7;
      x[k % n] += 1e-300; /* the next pass depends on this one */
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    double t = ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / reps / 1e3;
    if (t < best) best = t;
  }
  printf("us_per_pass %.4f\nchecksum %g\n", best, acc);
  free(x);
  free(g);
  return 0;
}
