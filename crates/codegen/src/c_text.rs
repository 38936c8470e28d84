//! The fixed C text of a generated controller (super::emit_c fills in the tables, the
//! chains and the law): the block and section helpers, the canceller, N, the step's frame
//! and the API. Each computes what super::exec computes, in the same order.

pub const HELPER_UPDATE: &str = r#"/* x <- A x + B u (dense) or x <- x + (E x + F u) (increment), A, B row-major. */
static void update(const levsim_real *a, const levsim_real *b, int n, int ni, int increment,
                   levsim_real *x, levsim_real *nx, const levsim_real *u)
{
    int i, j;
    for (i = 0; i < n; ++i) {
        levsim_real acc = 0;
        for (j = 0; j < n; ++j)
            acc = acc + a[i * n + j] * x[j];
        for (j = 0; j < ni; ++j)
            acc = acc + b[i * ni + j] * u[j];
        nx[i] = increment ? x[i] + acc : acc;
    }
    for (i = 0; i < n; ++i)
        x[i] = nx[i];
}

"#;

pub const HELPER_SISO: &str = r#"/* A SISO block: y = D u + C x, then the state update. */
static levsim_real block_siso(const levsim_real *a, const levsim_real *b, const levsim_real *c,
                              levsim_real d, int n, int increment, levsim_real *x,
                              levsim_real *nx, levsim_real u)
{
    levsim_real y = d * u;
    int j;
    for (j = 0; j < n; ++j)
        y = y + c[j] * x[j];
    update(a, b, n, 1, increment, x, nx, &u);
    return y;
}

"#;

pub const HELPER_MIMO: &str = r#"/* A MIMO block: y = C x + D u, then the state update. */
static void block_mimo(const levsim_real *a, const levsim_real *b, const levsim_real *c,
                       const levsim_real *d, int n, int ni, int no, int increment,
                       levsim_real *x, levsim_real *nx, const levsim_real *u, levsim_real *y)
{
    int r, j;
    for (r = 0; r < no; ++r) {
        levsim_real acc = 0;
        for (j = 0; j < n; ++j)
            acc = acc + c[r * n + j] * x[j];
        for (j = 0; j < ni; ++j)
            acc = acc + d[r * ni + j] * u[j];
        y[r] = acc;
    }
    update(a, b, n, ni, increment, x, nx, u);
}

"#;

pub const HELPER_DF2T: &str = r#"/* Transposed direct form II of order n: y = b0 u + s0, s_i = (b_{i+1} u - a_{i+1} y) + s_{i+1}. */
static levsim_real df2t(const levsim_real *b, const levsim_real *a, int n, levsim_real *s,
                        levsim_real u)
{
    levsim_real y;
    int i;
    if (n == 0)
        return b[0] * u;
    y = b[0] * u + s[0];
    for (i = 0; i < n - 1; ++i)
        s[i] = (b[i + 1] * u - a[i] * y) + s[i + 1];
    s[n - 1] = b[n] * u - a[n - 1] * y;
    return y;
}

"#;

pub const FIR: &str = r#"/* The feedthrough canceller (eq. 12): ft = sum_i H_i (u[k-i] - u_bar), per tap and row the
 * four products summed lane by lane, the lanes added as (c0 + c1) + (c2 + c3). The history
 * is a ring stored twice over, newest first from head. */
static void estimate(const levsim_controller *c, levsim_real ft[6])
{
    levsim_real acc[6][4];
    int i, r, k;
    for (r = 0; r < 6; ++r)
        for (k = 0; k < 4; ++k)
            acc[r][k] = 0;
    for (i = 0; i < NTAPS; ++i)
        for (r = 0; r < 6; ++r)
            for (k = 0; k < 4; ++k)
                acc[r][k] = acc[r][k] + TAPS[(i * 6 + r) * 4 + k] * c->ring[c->head + i][k];
    for (r = 0; r < 6; ++r)
        ft[r] = (acc[r][0] + acc[r][1]) + (acc[r][2] + acc[r][3]);
}

static void push(levsim_controller *c, const levsim_real du[4])
{
    int k;
    c->head = c->head == 0 ? NTAPS - 1 : c->head - 1;
    for (k = 0; k < 4; ++k) {
        c->ring[c->head][k] = du[k];
        c->ring[c->head + NTAPS][k] = du[k];
    }
}

"#;

pub const RECOUPLE: &str = r#"/* eq. (13): u = N [u_z, u_phi, u_theta]. */
static void recouple(const levsim_real u3[3], levsim_real u4[4])
{
    int r, k;
    for (r = 0; r < 4; ++r) {
        levsim_real acc = 0;
        for (k = 0; k < 3; ++k)
            acc = acc + N[r * 3 + k] * u3[k];
        u4[r] = acc;
    }
}

"#;

pub const STEP_OPEN: &str = r#"/* One sample (Figs. 6 and 8): offsets and feedthrough removed, M, the law, the pulses, N,
 * the trim and the DAC limit. */
static void step(levsim_controller *c, uint64_t seq, const levsim_real zeta_v[6],
                 levsim_real u_v[4])
{
    levsim_real ft[6], d[6], v[5], dist[3], t[4], du[4];
    levsim_real y[6], k[4], t4[4];
    int i, j;
"#;

pub const STEP_MIDDLE: &str = r#"    for (i = 0; i < 6; ++i)
        d[i] = (zeta_v[i] - ZETA_TRIM[i]) - ft[i];
    /* eq. (13): v = M (zeta - zeta_trim - ft) */
    for (i = 0; i < 5; ++i) {
        levsim_real acc = 0;
        for (j = 0; j < 6; ++j)
            acc = acc + M[i * 6 + j] * d[j];
        v[i] = acc;
    }
    for (i = 0; i < 3; ++i)
        dist[i] = 0;
"#;

pub const STEP_CLOSE_1: &str = r#"    for (i = 0; i < 4; ++i) {
        levsim_real u = U_BAR + du[i];
        u_v[i] = u > DAC_LIMIT ? DAC_LIMIT : (u < -DAC_LIMIT ? -DAC_LIMIT : u);
        du[i] = u_v[i] - U_BAR; /* the canceller is driven by what the DAC applies */
    }
"#;

pub const STEP_CLOSE_2: &str = r#"    (void)seq;
    (void)y;
    (void)k;
    (void)t4;
    (void)t;
    (void)d;
}

"#;

pub const API: &str = r#"void levsim_controller_init(levsim_controller *c)
{
    int i, k;
    for (i = 0; i < (int)(sizeof c->ring / sizeof c->ring[0]); ++i)
        for (k = 0; k < 4; ++k)
            c->ring[i][k] = 0;
    c->head = 0;
    for (i = 0; i < (int)(sizeof c->x / sizeof c->x[0]); ++i)
        c->x[i] = 0;
    for (i = 0; i < (int)(sizeof c->nx / sizeof c->nx[0]); ++i)
        c->nx[i] = 0;
    c->last_seq = 0;
    c->have_last = 0;
    for (k = 0; k < 4; ++k)
        c->last_u[k] = U_BAR;
}

int levsim_controller_step(levsim_controller *c, uint64_t seq, const levsim_real zeta_v[6],
                           levsim_real u_v[4])
{
    int how = 1, k;
    if (c->have_last) {
        if (seq == c->last_seq) {
            for (k = 0; k < 4; ++k)
                u_v[k] = c->last_u[k];
            return 0;
        }
        if (seq < c->last_seq) {
            levsim_controller_init(c);
            how = 2;
        }
    }
    step(c, seq, zeta_v, u_v);
    c->have_last = 1;
    c->last_seq = seq;
    for (k = 0; k < 4; ++k)
        c->last_u[k] = u_v[k];
    return how;
}
"#;
