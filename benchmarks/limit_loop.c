/* The limit proxy of issue 17: Fig. 3 (vpm+dob, closed-form theta, inverse order "pre", QS input u) written
 * by hand as plain C difference equations, to time the compiled toolbox loop against.
 *
 * It follows the readings of tests/reference_vpm_loop.py (R1-R12): theta on the plant output, the
 * switch (45) replaces the plant's coefficients from sample k_s on, d(k) = d_ext(k) + A cos(g y(k-1)) (43),
 * phi = P[u] (QS), theta_hat = clip(y / phi, lo, hi) held while |phi| < guard, theta_m = Q[theta_hat] (Q at
 * rest at 1), u_ff = F[r(k + p) / theta_m], u_d = Q_d[u(k - p) - F[y / theta_m]], u = u_fb + u_ff + u_d.
 * Every filter is y(k) = sum_l b_l u(k - l) - sum_i a_i y(k - i) (den[0] = 1), histories newest first.
 * benchmarks/bench_suite.py compiles it with gcc -O2 and checks its e against simulate() to 1e-12.
 */
#include <math.h>

#define NMAX 8
typedef struct { int n; double a[NMAX], b[NMAX + 1], uh[NMAX], yh[NMAX]; } de_t;

static void de_init(de_t* f, int n, const double* b, const double* a, double rest) {
  f->n = n;
  for (int i = 0; i <= n; ++i) f->b[i] = b[i];
  for (int i = 0; i < n; ++i) { f->a[i] = a[i]; f->uh[i] = rest; f->yh[i] = rest; }
}
static inline double de_out(const de_t* f, double u) {
  double fb = 0.0, ff = 0.0;
  for (int i = 0; i < f->n; ++i) { fb += f->a[i] * f->yh[i]; ff += f->b[i + 1] * f->uh[i]; }
  return -fb + f->b[0] * u + ff;
}
static inline void de_push(de_t* f, double u, double y) {
  for (int i = f->n - 1; i > 0; --i) { f->uh[i] = f->uh[i - 1]; f->yh[i] = f->yh[i - 1]; }
  if (f->n) { f->uh[0] = u; f->yh[0] = y; }
}
static inline double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* filt: 6 filters (plant, plant after the switch, controller, F, Q, Q_d) as n, b[n + 1], a[n] each.
 * r has N + p samples; theta, d_ext and the outputs e, u, theta_hat have N. Returns 0. */
int limit_loop(long N, int p, const int* n, const double* const* b, const double* const* a, const double* r,
               const double* theta, const double* d_ext, double cos_amp, double cos_gain, long k_switch,
               double lo, double hi, double guard, double* e_out, double* u_out, double* th_out) {
  de_t P, M, C, F, Finv, Q, Qd;
  double u_delay[NMAX] = {0.0};
  de_init(&P, n[0], b[0], a[0], 0.0);
  de_init(&M, n[0], b[0], a[0], 0.0);
  de_init(&C, n[2], b[2], a[2], 0.0);
  de_init(&F, n[3], b[3], a[3], 0.0);
  de_init(&Finv, n[3], b[3], a[3], 0.0);
  de_init(&Q, n[4], b[4], a[4], 1.0);
  de_init(&Qd, n[5], b[5], a[5], 0.0);
  double theta_prev = clip(1.0, lo, hi), y_prev = 0.0;
  for (long k = 0; k < N; ++k) {
    if (k == k_switch) { for (int i = 0; i <= n[1]; ++i) P.b[i] = b[1][i]; for (int i = 0; i < n[1]; ++i) P.a[i] = a[1][i]; }
    double w = de_out(&P, 0.0);
    double y = theta[k] * w;
    double d = d_ext[k] + cos_amp * cos(cos_gain * y_prev);
    double phi = de_out(&M, 0.0);
    double th = theta_prev;
    if (!(fabs(phi) < guard)) th = clip(y / phi, lo, hi);
    double thm = de_out(&Q, th);
    double e = r[k] - y;
    double u_fb = de_out(&C, e);
    double f_in = r[k + p] / thm;
    double u_ff = de_out(&F, f_in);
    double y_in = y / thm;
    double pinv = de_out(&Finv, y_in);
    double w_d = u_delay[p - 1] - pinv;
    double u_d = de_out(&Qd, w_d);
    double u = u_fb + u_ff + u_d;
    de_push(&P, u + d, w);
    de_push(&M, u, phi);
    de_push(&C, e, u_fb);
    de_push(&F, f_in, u_ff);
    de_push(&Q, th, thm);
    de_push(&Finv, y_in, pinv);
    de_push(&Qd, w_d, u_d);
    for (int i = p - 1; i > 0; --i) u_delay[i] = u_delay[i - 1];
    u_delay[0] = u;
    theta_prev = th; y_prev = y;
    e_out[k] = e; u_out[k] = u; th_out[k] = th;
  }
  return 0;
}
