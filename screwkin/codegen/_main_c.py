"""The example ``main.c`` written next to the generated kinematics (:func:`main_c`)."""

from __future__ import annotations

__all__ = ["main_c"]

_TEMPLATE = r"""/* Example use of the generated kinematics of screwkin (@PREFIX@.c, @PREFIX@.h).
 *
 * Reads poses from stdin, 12 numbers a line: px py pz (m), then the rotation matrix R row by
 * row. For each pose prints, one line each, with 17 significant digits (matrices row-major):
 *   q  <@NM@ motor coordinates>
 *   Jx <@NM@ x 6 entries>
 *   Jq <@NM@ x @NM@ entries>
 *   m  <@NL@ inverse margins, then the forward margin>
 *   G  <@NL1@ x 6 margin gradients>
 * Build: cc -O2 -o kin main.c @PREFIX@.c -lm
 */
#include <stdio.h>
#include <stdlib.h>

#include "@PREFIX@.h"

typedef int (*eval_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
typedef int (*work_fn)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);

/* Evaluate f(p, R) into the n_out output buffers (CasADi's calling convention). */
static int call(eval_fn f, work_fn work, const double *p, const double *R, double **out,
                int n_out) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, k;
  int status;
  const casadi_real **arg;
  casadi_real **res, *w;
  casadi_int *iw;
  work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  arg = malloc(sizeof(*arg) * (sz_arg > 2 ? sz_arg : 2));
  res = malloc(sizeof(*res) * (sz_res > n_out ? sz_res : n_out));
  iw = malloc(sizeof(*iw) * (sz_iw > 0 ? sz_iw : 1));
  w = malloc(sizeof(*w) * (sz_w > 0 ? sz_w : 1));
  arg[0] = p;
  arg[1] = R;
  for (k = 0; k < n_out; ++k) res[k] = out[k];
  status = f(arg, res, iw, w, 0);
  free(arg);
  free(res);
  free(iw);
  free(w);
  return status;
}

/* Print a rows x cols column-major matrix row by row. */
static void print_matrix(const char *tag, const double *a, int rows, int cols) {
  int i, j;
  printf("%s", tag);
  for (i = 0; i < rows; ++i)
    for (j = 0; j < cols; ++j) printf(" %.17g", a[i + rows * j]);
  printf("\n");
}

int main(void) {
  double p[3], Rrow[9], R[9];
  double q[@NM@], Jx[@NM@ * 6], Jq[@NM@ * @NM@], m[@NL1@], G[@NL1@ * 6];
  double *out_q[1] = {q}, *out_J[2] = {Jx, Jq}, *out_m[1] = {m}, *out_G[1] = {G};
  int i, j;
  while (scanf("%lf %lf %lf", &p[0], &p[1], &p[2]) == 3) {
    for (i = 0; i < 9; ++i)
      if (scanf("%lf", &Rrow[i]) != 1) return 1;
    for (i = 0; i < 3; ++i)
      for (j = 0; j < 3; ++j) R[i + 3 * j] = Rrow[3 * i + j]; /* to column-major */
    if (call(@PREFIX@_ik, @PREFIX@_ik_work, p, R, out_q, 1) ||
        call(@PREFIX@_jacobians, @PREFIX@_jacobians_work, p, R, out_J, 2) ||
        call(@PREFIX@_margins, @PREFIX@_margins_work, p, R, out_m, 1) ||
        call(@PREFIX@_margin_gradients, @PREFIX@_margin_gradients_work, p, R, out_G, 1))
      return 2;
    print_matrix("q", q, 1, @NM@);
    print_matrix("Jx", Jx, @NM@, 6);
    print_matrix("Jq", Jq, @NM@, @NM@);
    print_matrix("m", m, 1, @NL1@);
    print_matrix("G", G, @NL1@, 6);
  }
  return 0;
}
"""


def main_c(prefix: str, n_motors: int, n_limbs: int) -> str:
    """The text of ``main.c`` for the functions ``<prefix>_*`` with these output sizes."""
    text = _TEMPLATE.replace("@PREFIX@", prefix)
    text = text.replace("@NL1@", str(n_limbs + 1)).replace("@NL@", str(n_limbs))
    return text.replace("@NM@", str(n_motors))
