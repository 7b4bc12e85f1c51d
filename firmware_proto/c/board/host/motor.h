/*
 * One wheel motor and its encoder, for the host build: a port of mecanum_drive/sim/motor.py,
 * operation for operation (docs/sim.md, "Motor"), so that the same steps give the same doubles
 * (tests/protocol/test_protocol_board_host.py compares the two bit for bit).  Board sign, wheel
 * side of the gearbox.
 *
 * Speed: a first-order response to the target (time constant tau) whose acceleration is capped
 * at max_accel (exactly the cap while |target - speed| > cap * tau, then exponential), the
 * target clamped to max_speed; both phases in closed form, speed and angle.  Encoder:
 * floor(angle * counts_per_wheel_rad).  Measured speed: the true speed plus white Gaussian noise
 * (its own generator: the same distribution as the Python model, not the same draws).
 */

#ifndef MECANUM_HOST_MOTOR_H
#define MECANUM_HOST_MOTOR_H

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    double time_constant_s;
    double max_accel_radps2;
    double max_speed_radps;
    double counts_per_wheel_rad;
    double velocity_noise_radps;
    double friction_current_a;
    double current_per_radps_a;
    double current_per_radps2_a;
} motor_params_t;

typedef struct {
    motor_params_t params;
    double velocity_radps;
    double accel_radps2;
    double angle_rad;
    int64_t encoder_offset;
    uint64_t rng;
    bool have_spare;
    double spare;
} motor_t;

/* The Python model's defaults for the current terms. */
motor_params_t motor_default_params(void);
void motor_init(motor_t *motor, const motor_params_t *params, uint64_t seed);
/* Advance dt_s (> 0) towards target_radps; returns the angle travelled, rad. */
double motor_step(motor_t *motor, double target_radps, double dt_s);
int64_t motor_encoder_counts(const motor_t *motor);
double motor_measured_velocity_radps(motor_t *motor);
double motor_current_a(const motor_t *motor);
void motor_reset_encoder(motor_t *motor);

#endif
