/* The suspension rig's integrator: one corner of a spindle-coupled road simulator
   (McPherson front corner, three servo-hydraulic actuators under discrete PID control).

   Built at first use by rig_sim.core.kernel.build with the system C compiler
   (cc -O2 -fPIC -shared, cached in ~/.cache/rig_sim by the hash of this file) and called
   through ctypes; rig_sim.core.kernel.twin is its line-by-line pure-Python transcription.
   The equations are in docs/rig_model.md.

   The parameter layout below is THE layout: rig_sim.core.kernel.layout parses these
   #define lines (name, index into the flat parameter vector p) and
   rig_sim.core.params.param_vector fills p by these names.  Scalars are "#define NAME p[i]",
   per-axis vectors "#define NAME(i) p[i0 + (i)]" (axis i = x, y, z).

   State vector (RIG_NSTATE): 0-2 spindle position x y z [m], 3-5 velocity, 6-8 load pressure
   [Pa], 9-11 spool [-], 12-14 spool velocity, 15 strut (damper + friction) force through the
   top mount [N] - these RIG_NI are integrated -, 16-18 PID integrator, 19-21 filtered
   derivative, 22-24 previous measurement, 25-27 valve command held for this step (one-sample
   computation delay), 28-30 previous command.  The state is complete: simulating n1 steps and
   then n2 steps from the returned state equals simulating n1 + n2 steps.

   Output per controller step (RIG_NOUT): spindle force Fx Fy Fz (preload removed) [N],
   piston displacement x y z [m]. */

#define RIG_NPAR   74
#define RIG_NSTATE 31
#define RIG_NI     16
#define RIG_NOUT   6

/* --- parameter layout: scalars */
#define MH    p[0]        /* hub (knuckle, brake, lower strut) mass [kg] */
#define W     p[1]        /* static corner load (preload, removed) [N] */
#define KS    p[2]        /* wheel rate [N/m] */
#define GB    p[3]        /* jounce travel to bump-stop contact [m] */
#define KB2   p[4]        /* bump-stop k2 [N/m^2] */
#define KB4   p[5]        /* bump-stop k4 [N/m^4] */
#define GR    p[6]        /* rebound travel to rebound-stop contact [m] */
#define KR2   p[7]        /* rebound-stop k2 [N/m^2] */
#define KR4   p[8]        /* rebound-stop k4 [N/m^4] */
#define MR    p[9]        /* damper motion ratio [-] */
#define CCL   p[10]       /* compression low-speed slope [N s/m] */
#define CCH   p[11]       /* compression high-speed slope [N s/m] */
#define VKC   p[12]       /* compression knee velocity [m/s] */
#define CRL   p[13]       /* rebound low-speed slope [N s/m] */
#define CRH   p[14]       /* rebound high-speed slope [N s/m] */
#define VKR   p[15]       /* rebound knee velocity [m/s] */
#define VB    p[16]       /* rebound/compression hand-over velocity [m/s] */
#define FF    p[17]       /* strut Coulomb friction [N] */
#define VF    p[18]       /* friction smoothing velocity [m/s] */
#define KM    p[19]       /* strut top-mount rate, 0 = rigid [N/m] */
#define AX1   p[20]       /* wheel recession per jounce [-] */
#define AX2   p[21]       /* [1/m] */
#define AY1   p[22]       /* track change per jounce [-] */
#define AY2   p[23]       /* [1/m] */
#define KX    p[24]       /* longitudinal bushing stiffness [N/m] */
#define EX0   p[25]       /* longitudinal progression length [m] */
#define CX    p[26]       /* longitudinal bushing damping [N s/m] */
#define KY    p[27]       /* lateral bushing stiffness [N/m] */
#define EY0   p[28]       /* lateral progression length [m] */
#define CY    p[29]       /* lateral bushing damping [N s/m] */
#define CA    p[30]       /* seal viscous friction [N s/m] */
#define PS    p[31]       /* supply pressure [Pa] */
#define SQDPR p[32]       /* sqrt(valve rated pressure drop) [Pa^0.5] */
#define EPSP  p[33]       /* orifice regularising pressure [Pa] */
#define SU    p[34]       /* spool underlap fraction [-] */
#define ZV    p[35]       /* spool damping ratio [-] */
#define AD    p[36]       /* derivative filter pole exp(-dt/tau) [-] */
#define DT    p[37]       /* controller period [s] */

/* --- parameter layout: per-axis vectors */
#define M(i)  p[38 + (i)] /* moving mass per axis (hub + adapter + piston) [kg] */
#define MP(i) p[41 + (i)] /* piston mass per axis [kg] */
#define L(i)  p[44 + (i)] /* link length per axis [m] */
#define A(i)  p[47 + (i)] /* piston area per axis [m^2] */
#define KH(i) p[50 + (i)] /* oil column stiffness 4 B / V [Pa/m^3] */
#define QR(i) p[53 + (i)] /* valve rated flow [m^3/s] */
#define WV(i) p[56 + (i)] /* spool natural frequency [rad/s] */
#define KP(i) p[59 + (i)] /* PID proportional gain */
#define KI(i) p[62 + (i)] /* PID integral gain */
#define KD(i) p[65 + (i)] /* PID derivative gain */
#define KF(i) p[68 + (i)] /* command-rate feed-forward gain */
#define CL(i) p[71 + (i)] /* cross-port leakage [m^3/s/Pa] */
#include <math.h>

static double orif(double d, double eps) { return d / sqrt(sqrt(d * d + eps * eps)); }
/* The hyperbolic tangent as 1 - 2 / (exp(2 x) + 1): within 2e-16 of libm's (absolute), and about
   twice as fast (it was most of this kernel's time).  Beyond |x| = 19.5 the expression rounds to
   exactly +-1 in double precision, which is returned without calling exp.  The twin evaluates
   the same expression with math.exp. */
static double rig_tanh(double x)
{
    if (x > 19.5) return 1.0;
    if (x < -19.5) return -1.0;
    return 1.0 - 2.0 / (exp(2.0 * x) + 1.0);
}
static double clamp1(double u) { return u > 1.0 ? 1.0 : (u < -1.0 ? -1.0 : u); }

/* Forces of the suspension on the spindle, R = (rx, ry, rz) [N] (the body gets +R at the
   corner), and ds[15], the strut force's rate.  The suspension deflects with the spindle's
   motion relative to the body attachment: b = (displacement x y z, velocity x y z) of the
   attachment in the corner's axes, or NULL for a body fixed on the fixture (this rig). */
static void corner_suspension(const double *s, const double *b, const double *p, double *ds, double *R)
{
    double x = s[0], y = s[1], z = s[2], vx = s[3], vy = s[4], vz = s[5];
    if (b) { x -= b[0]; y -= b[1]; z -= b[2]; vx -= b[3]; vy -= b[4]; vz -= b[5]; }
    double dxk = AX1 + 2.0 * AX2 * z, dyk = AY1 + 2.0 * AY2 * z;
    double ex = x - (AX1 * z + AX2 * z * z), ey = y - (AY1 * z + AY2 * z * z);
    double evx = vx - dxk * vz, evy = vy - dyk * vz;
    double rx = KX * ex * (1.0 + (ex / EX0) * (ex / EX0)) + CX * evx;
    double ry = KY * ey * (1.0 + (ey / EY0) * (ey / EY0)) + CY * evy;
    double rz = W + KS * z;
    double d = z - GB;
    if (d > 0.0) { double d2 = d * d; rz += KB2 * d2 + KB4 * d2 * d2; }
    d = -GR - z;
    if (d > 0.0) { double d2 = d * d; rz -= KR2 * d2 + KR4 * d2 * d2; }
    double vd = MR * vz;
    double tc = rig_tanh(vd / VKC), tb = rig_tanh(vd / VB), tf = rig_tanh(vd / VF);
    double tr = VKR == VKC ? tc : rig_tanh(vd / VKR);      /* equal knees (the default): the same value */
    double fc = CCH * vd + (CCL - CCH) * VKC * tc;
    double fr = CRH * vd + (CRL - CRH) * VKR * tr;
    double w = 0.5 * (1.0 + tb);
    double fs = w * fc + (1.0 - w) * fr + FF * tf;   /* strut force of a rigid top mount */
    if (KM > 0.0) {
        /* Maxwell element: the top mount (rate KM) in series with the damper.  The strut
           force s[15] relaxes towards the damper law with the local time constant f'(vd)/KM
           (one Newton step of the damper law's inverse about the rod velocity vd). */
        double slope = w * (CCH + (CCL - CCH) * (1.0 - tc * tc))
                     + (1.0 - w) * (CRH + (CRL - CRH) * (1.0 - tr * tr))
                     + 0.5 * (1.0 - tb * tb) / VB * (fc - fr) + FF * (1.0 - tf * tf) / VF;
        if (slope < 0.1 * CCH) slope = 0.1 * CCH;
        ds[15] = KM * (fs - s[15]) / slope;
        fs = s[15];
    } else {
        ds[15] = 0.0;
    }
    rz += MR * fs;
    rz -= rx * dxk + ry * dyk;
    R[0] = rx; R[1] = ry; R[2] = rz;
}

/* The valves' flow-gain hand-over at null, tanh(spool / underlap), of the three actuators. */
static void corner_valve_signs(const double *s, const double *p, double *T)
{
    int i;
    for (i = 0; i < 3; i++) T[i] = rig_tanh(s[9 + i] / SU);
}

/* The valve flows Q of the three actuators (turbulent orifice, regularised at zero drop; spool
   clamped at its end stops), given their hand-over values T.  Split from corner_motion (and the
   hand-over from the flows) so that the vehicle kernel evaluates the twelve valves' independent
   chains of divisions, square roots and exponentials one after another. */
static void corner_flows(const double *s, const double *p, const double *T, double *Q)
{
    int i;
    for (i = 0; i < 3; i++) {
        double P = s[6 + i], sp = s[9 + i];
        double spc = clamp1(sp);
        Q[i] = QR(i) * spc * orif(PS - T[i] * P, EPSP) / SQDPR;
    }
}

/* The rig side of the corner with the valve command u held, the suspension forces R and the
   valve flows Q: actuators (links, oil columns, spools) and the spindle's motion; rates of
   states 0..14.  aux: 0-2 acceleration, 3-5 spindle force (preload removed), 6-8 load-cell
   force, 9-11 piston displacement. */
static void corner_motion(const double *s, const double *u, const double *p, const double *R, const double *Q,
                          double *ds, double *aux)
{
    const double x = s[0], y = s[1], z = s[2], vx = s[3], vy = s[4], vz = s[5];
    double Sx = sqrt(L(0) * L(0) - y * y - z * z);
    double Sy = sqrt(L(1) * L(1) - x * x - z * z);
    double Sz = sqrt(L(2) * L(2) - x * x - y * y);
    double J[3][3] = {{1.0, y / Sx, z / Sx}, {x / Sy, 1.0, z / Sy}, {x / Sz, y / Sz, 1.0}};
    double q[3] = {x + L(0) - Sx, y + L(1) - Sy, z + L(2) - Sz};
    double F[3] = {0.0, 0.0, 0.0}, fa[3];
    int i, j;
    for (i = 0; i < 3; i++) {
        double qd = J[i][0] * vx + J[i][1] * vy + J[i][2] * vz;
        double P = s[6 + i], sp = s[9 + i];
        ds[6 + i] = KH(i) * (Q[i] - A(i) * qd - CL(i) * P);
        ds[9 + i] = s[12 + i];
        ds[12 + i] = WV(i) * WV(i) * (u[i] - sp) - 2.0 * ZV * WV(i) * s[12 + i];
        fa[i] = P * A(i) - CA * qd;
        for (j = 0; j < 3; j++) F[j] += fa[i] * J[i][j];
        aux[9 + i] = q[i];
    }
    for (j = 0; j < 3; j++) {
        double a = (F[j] - R[j]) / M(j);
        ds[j] = s[3 + j];
        ds[3 + j] = a;
        aux[j] = a;
        aux[3 + j] = MH * a + R[j] - (j == 2 ? W : 0.0);
        aux[6 + j] = fa[j] - MP(j) * a;
    }
}

/* Time derivative of the continuous states (0..15) of the corner on its fixture. */
static void deriv(const double *s, const double *u, const double *p, double *ds, double *aux)
{
    double R[3], T[3], Q[3];
    corner_suspension(s, 0, p, ds, R);
    corner_valve_signs(s, p, T);
    corner_flows(s, p, T, Q);
    corner_motion(s, u, p, R, Q, ds, aux);
}

/* The discrete PID of the three actuators (one-sample computation delay): c = this step's
   command (N, N, m), aux from the derivative at the step's start; updates the controller
   states of s (16-24, 28-30) and returns the new valve command in unew (held next step).
   Measurement = load-cell force (x, y) or piston displacement (z). */
static void corner_pid(const double *c, double *s, const double *aux, const double *p, double *unew)
{
    const double dt = DT;
    int i;
    for (i = 0; i < 3; i++) {
        double meas = (i < 2) ? aux[6 + i] : aux[9 + i];
        double e = c[i] - meas;
        double dfl = AD * s[19 + i] + (1.0 - AD) * (-(meas - s[22 + i]) / dt);
        double dc = (c[i] - s[28 + i]) / dt;
        double ur = KP(i) * e + s[16 + i] + KD(i) * dfl + KF(i) * dc;
        if ((ur < 1.0 && ur > -1.0) || (ur >= 1.0 && e < 0.0) || (ur <= -1.0 && e > 0.0))
            s[16 + i] += KI(i) * e * dt;
        unew[i] = clamp1(ur);
        s[19 + i] = dfl;
        s[22 + i] = meas;
        s[28 + i] = c[i];
    }
}

/* Spool end stops after a step, then the new valve command is held (states 9-14, 25-27). */
static void corner_end_step(double *s, const double *unew)
{
    int i;
    for (i = 0; i < 3; i++) {
        if (s[9 + i] > 1.0) { s[9 + i] = 1.0; if (s[12 + i] > 0.0) s[12 + i] = 0.0; }
        if (s[9 + i] < -1.0) { s[9 + i] = -1.0; if (s[12 + i] < 0.0) s[12 + i] = 0.0; }
        s[25 + i] = unew[i];
    }
}

/* Simulate n controller steps.  cmd: n x 3 (N, N, m); state: RIG_NSTATE, updated in place;
   out: n x RIG_NOUT (spindle force at the start of each step, piston displacement).
   Returns 0, or 1 + the step at which the state became non-finite. */
int rig_simulate(int n, const double *cmd, const double *p, double *state, double *out)
{
    double k1[RIG_NI], k2[RIG_NI], k3[RIG_NI], k4[RIG_NI], tmp[RIG_NSTATE], aux[12], auxd[12], u[3];
    int k, i;
    const double dt = DT;
    for (k = 0; k < n; k++) {
        double *s = state;
        const double *c = cmd + 3 * k;
        for (i = 0; i < 3; i++) u[i] = s[25 + i];
        deriv(s, u, p, k1, aux);
        for (i = 0; i < 3; i++) { out[RIG_NOUT * k + i] = aux[3 + i]; out[RIG_NOUT * k + 3 + i] = aux[9 + i]; }
        double unew[3];
        corner_pid(c, s, aux, p, unew);
        /* classical RK4 over one controller period with the held valve command */
        for (i = 0; i < RIG_NI; i++) tmp[i] = s[i] + 0.5 * dt * k1[i];
        deriv(tmp, u, p, k2, auxd);
        for (i = 0; i < RIG_NI; i++) tmp[i] = s[i] + 0.5 * dt * k2[i];
        deriv(tmp, u, p, k3, auxd);
        for (i = 0; i < RIG_NI; i++) tmp[i] = s[i] + dt * k3[i];
        deriv(tmp, u, p, k4, auxd);
        for (i = 0; i < RIG_NI; i++) s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        corner_end_step(s, unew);
        for (i = 0; i < RIG_NI; i++) if (!isfinite(s[i])) return k + 1;
    }
    return 0;
}

/* The layout this library was built with: sizes[0..3] = RIG_NPAR, RIG_NSTATE, RIG_NI, RIG_NOUT
   (the loader checks them against the parsed layout). */
void rig_kernel_sizes(int *sizes)
{
    sizes[0] = RIG_NPAR;
    sizes[1] = RIG_NSTATE;
    sizes[2] = RIG_NI;
    sizes[3] = RIG_NOUT;
}
