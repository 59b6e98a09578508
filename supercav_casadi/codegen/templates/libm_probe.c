/* libm_probe.c -- sin and cos of N seeded arguments uniform in [-4, 4] (the model's angles
 * and products of them), printed exactly (%a), one line each:  ./libm_probe N
 * Two runs agree line for line exactly when the two libms round these arguments the same
 * (tests/test_qemu_bits.py, scripts/doc_numbers.py: the host's FMA and portable builds of
 * glibc's sin and cos, and armhf's glibc under qemu-arm). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

int main(int argc, char** argv) {
  unsigned long long s = 88172645463325252ULL; /* xorshift64 */
  long n = argc > 1 ? atol(argv[1]) : 100000, i;
  for (i = 0; i < n; ++i) {
    double x;
    s ^= s << 13;
    s ^= s >> 7;
    s ^= s << 17;
    x = (double)(s >> 11) / 9007199254740992.0 * 8.0 - 4.0;
    printf("%a %a %a\n", x, sin(x), cos(x));
  }
  return 0;
}
