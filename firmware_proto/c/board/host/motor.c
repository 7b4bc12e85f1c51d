/* The host build's motor model (motor.h): mecanum_drive/sim/motor.py in C. */

#include "motor.h"

#include <math.h>

/* A speed this close to its target is snapped onto it, rad/s (motor.py's SETTLED_RADPS). */
#define SETTLED_RADPS (1e-12)

motor_params_t motor_default_params(void)
{
    motor_params_t p;

    p.time_constant_s = 0.03;
    p.max_accel_radps2 = 200.0;
    p.max_speed_radps = 25.0;
    p.counts_per_wheel_rad = 4096.0 * 14.0 / (2.0 * 3.141592653589793);
    p.velocity_noise_radps = 0.0;
    p.friction_current_a = 0.2;
    p.current_per_radps_a = 0.05;
    p.current_per_radps2_a = 0.01;
    return p;
}

void motor_init(motor_t *motor, const motor_params_t *params, uint64_t seed)
{
    motor->params = *params;
    motor->velocity_radps = 0.0;
    motor->accel_radps2 = 0.0;
    motor->angle_rad = 0.0;
    motor->encoder_offset = 0;
    motor->rng = seed * 2u + 1u; /* never 0 */
    motor->have_spare = false;
    motor->spare = 0.0;
}

/* Speed after dt_s and the angle travelled, closed form (motor.py's _respond, term by term). */
static void respond(double omega0, double target, double dt_s, double tau_s, double max_accel,
                    double *omega_out, double *travelled_out)
{
    double error = target - omega0;
    double omega = omega0;
    double travelled = 0.0;
    double remaining = dt_s;
    double knee = max_accel * tau_s;
    double one_minus_decay;

    if (fabs(error) > knee) {
        double direction = copysign(1.0, error);
        double t_limited = (fabs(error) - knee) / max_accel;
        double t1 = remaining < t_limited ? remaining : t_limited;
        double accel = direction * max_accel;

        travelled += omega * t1 + 0.5 * accel * t1 * t1;
        omega += accel * t1;
        remaining -= t1;
        if (remaining <= 0.0) {
            *omega_out = omega;
            *travelled_out = travelled;
            return;
        }
        omega = target - direction * knee;
        error = target - omega;
    }
    one_minus_decay = -expm1(-remaining / tau_s);
    travelled += target * remaining - error * tau_s * one_minus_decay;
    omega = target - error * (1.0 - one_minus_decay);
    *omega_out = omega;
    *travelled_out = travelled;
}

double motor_step(motor_t *motor, double target_radps, double dt_s)
{
    const motor_params_t *p = &motor->params;
    double target = target_radps;
    double omega0 = motor->velocity_radps;
    double omega;
    double travelled;

    if (!(dt_s > 0.0) || target_radps != target_radps) {
        return 0.0;
    }
    if (-p->max_speed_radps > target) {
        target = -p->max_speed_radps;
    }
    if (p->max_speed_radps < target) {
        target = p->max_speed_radps;
    }
    respond(omega0, target, dt_s, p->time_constant_s, p->max_accel_radps2, &omega, &travelled);
    if (fabs(target - omega) <= SETTLED_RADPS) {
        omega = target; /* settled: from here on the speed is exactly constant */
    }
    motor->velocity_radps = omega;
    motor->accel_radps2 = (omega - omega0) / dt_s;
    motor->angle_rad += travelled;
    return travelled;
}

static int64_t raw_edges(const motor_t *motor)
{
    return (int64_t)floor(motor->angle_rad * motor->params.counts_per_wheel_rad);
}

int64_t motor_encoder_counts(const motor_t *motor)
{
    return raw_edges(motor) - motor->encoder_offset;
}

/* xorshift64*, then Box-Muller: a standard normal draw. */
static double uniform(motor_t *motor)
{
    motor->rng ^= motor->rng >> 12;
    motor->rng ^= motor->rng << 25;
    motor->rng ^= motor->rng >> 27;
    return ((double)((motor->rng * 2685821657736338717ull) >> 11) + 0.5) / 9007199254740992.0;
}

static double normal(motor_t *motor)
{
    double r;
    double a;

    if (motor->have_spare) {
        motor->have_spare = false;
        return motor->spare;
    }
    r = sqrt(-2.0 * log(uniform(motor)));
    a = 2.0 * 3.141592653589793 * uniform(motor);
    motor->spare = r * sin(a);
    motor->have_spare = true;
    return r * cos(a);
}

double motor_measured_velocity_radps(motor_t *motor)
{
    double sigma = motor->params.velocity_noise_radps;

    if (!(sigma > 0.0)) {
        return motor->velocity_radps;
    }
    return motor->velocity_radps + sigma * normal(motor);
}

double motor_current_a(const motor_t *motor)
{
    const motor_params_t *p = &motor->params;
    double omega = motor->velocity_radps;
    double coulomb = omega != 0.0 ? copysign(p->friction_current_a, omega) : 0.0;

    return coulomb + p->current_per_radps_a * omega + p->current_per_radps2_a * motor->accel_radps2;
}

void motor_reset_encoder(motor_t *motor)
{
    motor->encoder_offset = raw_edges(motor);
}
