/* The full-vehicle rig's integrator: four corners of the suspension rig (each the McPherson
   corner, its three servo-hydraulic actuators and their discrete PID of suspension_kernel.c,
   included below) coupled through the vehicle body, a rigid sprung mass that heaves, rolls and
   pitches on four elastomer isolators (the "body support") and is held in x, y and yaw by a
   restraint.  Each corner's suspension deflects with the spindle's motion relative to the body
   at its corner point and reacts on the body there; the anti-roll bars couple left and right.

   Built at first use by rig_sim.core.kernel.build (with suspension_kernel.c next to it,
   cached by the hash of both files) and called through ctypes; rig_sim.core.kernel.vehicle_twin
   is its line-by-line pure-Python transcription.  The equations are in docs/rig_model.md
   ("The full-vehicle rig").

   Parameter vector p: four corner blocks of RIG_NPAR (FL, FR, RL, RR; the corner layout of
   suspension_kernel.c, each corner's block in its own axes), then the body block q below.
   rig_sim.core.kernel.layout parses the "#define NAME q[i]" lines (the body layout) as it
   parses the corner's.

   Corner axes: x forward, z up for every corner; y points to the vehicle's outside (left
   corners: y left, right corners: y right), so the right corners are the left corner mirrored
   (track change on jounce is outwards on both sides).  Commands and outputs are in vehicle
   axes (ISO 8855: y left); the kernel mirrors the right corners' lateral channels.

   State vector (VEH_NSTATE): four corner blocks of RIG_NSTATE (the corner's states, in the
   corner's axes), then the body: 0 heave of the CG [m], 1 roll [rad] (+ = left side up),
   2 pitch [rad] (+ = nose down), 3-5 their rates.  Integrated by RK4: the corners' first RIG_NI
   states and the body's six.

   Output per controller step (VEH_NOUT): per corner (FL, FR, RL, RR) spindle force Fx Fy Fz
   (preload removed, vehicle axes) [N] and piston displacement x y z [m] (y in the corner's
   axes), then the body's heave [m], roll, pitch [rad]. */

#include "suspension_kernel.c"

#define VEH_NCORNER 4
#define VEH_NBODY   17
#define VEH_NPAR    (VEH_NCORNER * RIG_NPAR + VEH_NBODY)
#define VEH_NSTATE  (VEH_NCORNER * RIG_NSTATE + 6)
#define VEH_NOUT    (VEH_NCORNER * RIG_NOUT + 3)

/* --- body parameter layout (q = p + VEH_NCORNER * RIG_NPAR) */
#define BM    q[0]        /* sprung mass [kg] */
#define BIXX  q[1]        /* roll inertia about the restraint axis [kg m^2] */
#define BIYY  q[2]        /* pitch inertia about the restraint axis [kg m^2] */
#define XF    q[3]        /* front axle ahead of the CG [m] */
#define XR    q[4]        /* rear axle behind the CG [m] */
#define TF    q[5]        /* front track [m] */
#define TR    q[6]        /* rear track [m] */
#define ZA    q[7]        /* corner points (wheel-centre height) relative to the CG, up + [m] */
#define ZRS   q[8]        /* restraint (x, y, yaw) height relative to the CG, up + [m] */
#define KAF   q[9]        /* front anti-roll bar rate at the wheel [N/m] */
#define KAR   q[10]       /* rear anti-roll bar rate at the wheel [N/m] */
#define KBZ   q[11]       /* body support: heave rate [N/m] */
#define KBX   q[12]       /* body support: roll rate [N m/rad] */
#define KBY   q[13]       /* body support: pitch rate [N m/rad] */
#define CBZ   q[14]       /* body support: heave damping [N s/m] */
#define CBX   q[15]       /* body support: roll damping [N m s/rad] */
#define CBY   q[16]       /* body support: pitch damping [N m s/rad] */

/* The corner block's static load and controller period (the corner's macros, p = its block). */
static double corner_static_load(const double *p) { return W; }
static double corner_period(const double *p) { return DT; }

/* Corner c's point on the body (vehicle axes, from the CG) and its side (+1 left, -1 right). */
static void corner_point(int c, const double *q, double *xc, double *yc, double *sg)
{
    int front = c < 2, left = (c % 2) == 0;
    *xc = front ? XF : -XR;
    *sg = left ? 1.0 : -1.0;
    *yc = *sg * 0.5 * (front ? TF : TR);
}

/* Time derivative of the integrated states with the valve commands u (4 x 3, corner axes)
   held.  aux: 4 x 12, each corner's aux of corner_motion (corner axes). */
static void vehicle_deriv(const double *s, const double *u, const double *p, double *ds, double *aux)
{
    const double *q = p + VEH_NCORNER * RIG_NPAR;
    const double *bs = s + VEH_NCORNER * RIG_NSTATE;
    const double arm = ZA - ZRS;      /* corner point below the restraint: horizontal lever */
    double R[VEH_NCORNER][3], zrel[VEH_NCORNER], T[3 * VEH_NCORNER], Q[3 * VEH_NCORNER];
    double fz = 0.0, mx = 0.0, my = 0.0;
    int c;
    for (c = 0; c < VEH_NCORNER; c++) {
        double xc, yc, sg, b[6];
        corner_point(c, q, &xc, &yc, &sg);
        /* the corner point's displacement and velocity, rotation about the restraint axis */
        b[0] = arm * bs[2];
        b[1] = sg * (-arm * bs[1]);
        b[2] = bs[0] + yc * bs[1] - xc * bs[2];
        b[3] = arm * bs[5];
        b[4] = sg * (-arm * bs[4]);
        b[5] = bs[3] + yc * bs[4] - xc * bs[5];
        corner_suspension(s + c * RIG_NSTATE, b, p + c * RIG_NPAR, ds + c * RIG_NSTATE, R[c]);
        zrel[c] = s[c * RIG_NSTATE + 2] - b[2];
    }
    /* the twelve valves: hand-over values, then flows (independent chains, one after another) */
    for (c = 0; c < VEH_NCORNER; c++) corner_valve_signs(s + c * RIG_NSTATE, p + c * RIG_NPAR, T + 3 * c);
    for (c = 0; c < VEH_NCORNER; c++) corner_flows(s + c * RIG_NSTATE, p + c * RIG_NPAR, T + 3 * c, Q + 3 * c);
    /* anti-roll bars: a force pair on the left and right wheels, reacted on the body */
    double fa = KAF * (zrel[0] - zrel[1]), fb = KAR * (zrel[2] - zrel[3]);
    R[0][2] += fa; R[1][2] -= fa; R[2][2] += fb; R[3][2] -= fb;
    for (c = 0; c < VEH_NCORNER; c++) {
        const double *pc = p + c * RIG_NPAR;
        double xc, yc, sg;
        corner_point(c, q, &xc, &yc, &sg);
        corner_motion(s + c * RIG_NSTATE, u + 3 * c, pc, R[c], Q + 3 * c, ds + c * RIG_NSTATE, aux + 12 * c);
        /* the body gets +R at the corner point; the static load is the body's weight share */
        double rz = R[c][2] - corner_static_load(pc);
        fz += rz;
        mx += yc * rz - arm * sg * R[c][1];
        my += arm * R[c][0] - xc * rz;
    }
    double *db = ds + VEH_NCORNER * RIG_NSTATE;
    db[0] = bs[3];
    db[1] = bs[4];
    db[2] = bs[5];
    fz -= KBZ * bs[0] + CBZ * bs[3];
    mx -= KBX * bs[1] + CBX * bs[4];
    my -= KBY * bs[2] + CBY * bs[5];
    db[3] = fz / BM;
    db[4] = mx / BIXX;
    db[5] = my / BIYY;
}

/* RK4 stage state: tmp = s + h * k on the integrated states. */
static void vehicle_stage(const double *s, const double *k, double h, double *tmp)
{
    int c, i;
    for (c = 0; c < VEH_NCORNER; c++)
        for (i = 0; i < RIG_NI; i++) tmp[c * RIG_NSTATE + i] = s[c * RIG_NSTATE + i] + h * k[c * RIG_NSTATE + i];
    for (i = VEH_NCORNER * RIG_NSTATE; i < VEH_NSTATE; i++) tmp[i] = s[i] + h * k[i];
}

/* Simulate n controller steps.  cmd: n x 12 (per corner FL FR RL RR: N, N, m, vehicle axes);
   state: VEH_NSTATE, updated in place; out: n x VEH_NOUT.
   Returns 0, or 1 + the step at which the state became non-finite. */
int vehicle_simulate(int n, const double *cmd, const double *p, double *state, double *out)
{
    double k1[VEH_NSTATE], k2[VEH_NSTATE], k3[VEH_NSTATE], k4[VEH_NSTATE], tmp[VEH_NSTATE];
    double aux[12 * VEH_NCORNER], auxd[12 * VEH_NCORNER], u[3 * VEH_NCORNER];
    const double dt = corner_period(p);    /* the corner blocks' DT (all equal) */
    int k, c, i;
    for (i = 0; i < VEH_NSTATE; i++) tmp[i] = state[i];
    for (k = 0; k < n; k++) {
        double *s = state, unew[3 * VEH_NCORNER];
        double *o = out + VEH_NOUT * k;
        for (c = 0; c < VEH_NCORNER; c++)
            for (i = 0; i < 3; i++) u[3 * c + i] = s[c * RIG_NSTATE + 25 + i];
        vehicle_deriv(s, u, p, k1, aux);
        for (c = 0; c < VEH_NCORNER; c++) {
            double sg = (c % 2) == 0 ? 1.0 : -1.0, cc[3];
            const double *cv = cmd + 12 * k + 3 * c;
            const double *a = aux + 12 * c;
            o[RIG_NOUT * c + 0] = a[3];
            o[RIG_NOUT * c + 1] = sg * a[4];
            o[RIG_NOUT * c + 2] = a[5];
            for (i = 0; i < 3; i++) o[RIG_NOUT * c + 3 + i] = a[9 + i];
            cc[0] = cv[0]; cc[1] = sg * cv[1]; cc[2] = cv[2];
            corner_pid(cc, s + c * RIG_NSTATE, a, p + c * RIG_NPAR, unew + 3 * c);
        }
        for (i = 0; i < 3; i++) o[RIG_NOUT * VEH_NCORNER + i] = s[VEH_NCORNER * RIG_NSTATE + i];
        vehicle_stage(s, k1, 0.5 * dt, tmp);
        vehicle_deriv(tmp, u, p, k2, auxd);
        vehicle_stage(s, k2, 0.5 * dt, tmp);
        vehicle_deriv(tmp, u, p, k3, auxd);
        vehicle_stage(s, k3, dt, tmp);
        vehicle_deriv(tmp, u, p, k4, auxd);
        for (c = 0; c < VEH_NCORNER; c++) {
            double *sc = s + c * RIG_NSTATE;
            const int o0 = c * RIG_NSTATE;
            for (i = 0; i < RIG_NI; i++)
                sc[i] += dt / 6.0 * (k1[o0 + i] + 2.0 * k2[o0 + i] + 2.0 * k3[o0 + i] + k4[o0 + i]);
            corner_end_step(sc, unew + 3 * c);
        }
        for (i = VEH_NCORNER * RIG_NSTATE; i < VEH_NSTATE; i++)
            s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        for (i = 0; i < VEH_NSTATE; i++) if (!isfinite(s[i])) return k + 1;
    }
    return 0;
}

/* The layout this library was built with: sizes[0..5] = VEH_NPAR, VEH_NSTATE, VEH_NOUT,
   VEH_NBODY, RIG_NPAR, RIG_NSTATE (the loader checks them against the parsed layouts). */
void vehicle_kernel_sizes(int *sizes)
{
    sizes[0] = VEH_NPAR;
    sizes[1] = VEH_NSTATE;
    sizes[2] = VEH_NOUT;
    sizes[3] = VEH_NBODY;
    sizes[4] = RIG_NPAR;
    sizes[5] = RIG_NSTATE;
}
