/* Firmware example: the generated float D-ARC controller vcm_k1_float (first-order D-ARC,
 * shape (4, 1, 1)) with the parameters of darcgen/cases/vcm_firmware.toml runs at 25 us
 * against the ZOH-discretised 12th-order VCM and tracks the case's septic seek (no runout).
 * Units: ms, um, V.
 *
 * The sampling interrupt of a real drive would do exactly what one loop iteration does here:
 * read y, compute the reference, call vcm_k1_float_step_rk4_compensated (its xc keeps what float
 * rounding takes from the state update), write u to the DAC. The plant is
 * simulated in double; the controller is all float (build with -Wdouble-promotion).
 *
 * Built and run by `make firmware-example`; vcm_plant.h and vcm_k1_float_params.h are written
 * by make_plant.py from the case file.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>

#include "vcm_k1_float.h"
#include "vcm_k1_float_params.h"
#include "vcm_plant.h"

#if VCM_K1_FLOAT_NYR != 3
#error "the seek reference below provides y_r, y_r' and y_r''"
#endif

#define PRINT_EVERY 20 /* samples: every 0.5 ms */

/* Septic seek y_f s^4 (35 - 84 s + 70 s^2 - 20 s^3), s = t / t_f, and its two derivatives. */
static void seek_reference(double t, float yr[VCM_K1_FLOAT_NYR])
{
    const double yf = VCM_SEEK_UM, tf = VCM_SEEK_MS;
    const double s = t < tf ? t / tf : 1.0, r = 1.0 - s;
    yr[0] = (float)(yf * s * s * s * s * (35.0 + s * (-84.0 + s * (70.0 - 20.0 * s))));
    yr[1] = (float)(yf / tf * 140.0 * s * s * s * r * r * r);
    yr[2] = (float)(yf / (tf * tf) * 420.0 * s * s * r * r * (1.0 - 2.0 * s));
}

/* The sampler reads y just before the new input is applied: y_j = C x_j + D u_{j-1}. */
static double plant_output(const double xp[VCM_PLANT_N], double u_prev)
{
    double y = vcm_plant_d * u_prev;
    int i;
    for (i = 0; i < VCM_PLANT_N; ++i) y += vcm_plant_c[i] * xp[i];
    return y;
}

static void plant_advance(double xp[VCM_PLANT_N], double u)
{
    double next[VCM_PLANT_N];
    int i, j;
    for (i = 0; i < VCM_PLANT_N; ++i) {
        next[i] = vcm_plant_bd[i] * u;
        for (j = 0; j < VCM_PLANT_N; ++j) next[i] += vcm_plant_ad[i][j] * xp[j];
    }
    for (i = 0; i < VCM_PLANT_N; ++i) xp[i] = next[i];
}

int main(void)
{
    const long steps = (long)(VCM_HORIZON_MS / VCM_DT_MS + 0.5);
    float x0[VCM_K1_FLOAT_NX] = {0.0F}, x[VCM_K1_FLOAT_NX], xc[VCM_K1_FLOAT_NX] = {0.0F};
    float yr[VCM_K1_FLOAT_NYR], u = 0.0F;
    double xp[VCM_PLANT_N] = {0.0}, e_seek = 0.0, e_settle = 0.0, e = 0.0, u2 = 0.0;
    long j;
    int i, status = vcm_k1_float_check_params(&VCM_K1_FLOAT_PARAMS);

    if (status != VCM_K1_FLOAT_OK) {
        printf("invalid parameters: status %d (vcm_k1_float.h lists the codes)\n", status);
        return 2;
    }
    /* controller at rest, theta_hat(0) = the design model, u-chain so that z_2(0) = 0 */
    for (i = 0; i < VCM_K1_FLOAT_NTHETA; ++i)
        x0[VCM_K1_FLOAT_X_THETA_HAT + i] = VCM_K1_FLOAT_THETA_HAT0[i];
    seek_reference(0.0, yr);
    vcm_k1_float_init_chain(&VCM_K1_FLOAT_PARAMS, x0, (float)plant_output(xp, 0.0), yr, NULL, x);

    printf("vcm_k1_float: seek %.1f um in %.1f ms, sample time %.3f ms (%ld samples)\n",
           VCM_SEEK_UM, VCM_SEEK_MS, VCM_DT_MS, steps);
    printf("%8s %12s %12s %10s\n", "t [ms]", "y [um]", "e [um]", "u [V]");
    for (j = 0; j <= steps; ++j) {
        const double t = (double)j * VCM_DT_MS;
        const double y = plant_output(xp, (double)u);
        seek_reference(t, yr);
        /* the case's step method, rk4 (its gains are tuned for it); the exact step would be
         * vcm_k1_float_step_compensated(&VCM_K1_FLOAT_PARAMS, &VCM_K1_FLOAT_DISCRETE, ...) */
        status = vcm_k1_float_step_rk4_compensated(&VCM_K1_FLOAT_PARAMS, x, xc, (float)y, yr, NULL,
                                                   (float)VCM_DT_MS, &u);
        e = y - (double)yr[0];
        if (j % PRINT_EVERY == 0) printf("%8.3f %12.4f %12.5f %10.4f\n", t, y, e, (double)u);
        if (status != VCM_K1_FLOAT_OK || !isfinite(e)) { /* a drive would hold u and count it */
            printf("diverged at t = %.3f ms (status %d)\n", t, status);
            return 1;
        }
        if (t <= VCM_SEEK_MS) e_seek = fmax(e_seek, fabs(e));
        else e_settle = fmax(e_settle, fabs(e));
        u2 += (double)u * (double)u;
        plant_advance(xp, (double)u);
    }
    printf("max |e| during the seek %.4f um, after it %.5f um, final e %.6f um, rms u %.3f V\n",
           e_seek, e_settle, e, sqrt(u2 / (double)(steps + 1)));
    return 0;
}
