/*
 * Steps the host build's motor model (firmware_proto/c/board/host/motor.c), for
 * tests/protocol/test_protocol_board_host.py, which steps mecanum_drive/sim/motor.py alike.
 *
 * stdin: "params TAU ACCEL MAX_SPEED COUNTS_PER_RAD", then "step TARGET DT" or "reset" lines.
 * stdout per step: the bits of speed, angle and current (hex) and the encoder count.
 */

#include <inttypes.h>
#include <stdio.h>
#include <string.h>

#include "motor.h"

static uint64_t bits_of(double value)
{
    uint64_t bits;

    memcpy(&bits, &value, sizeof(bits));
    return bits;
}

int main(void)
{
    motor_t motor;
    motor_params_t params = motor_default_params();
    char line[128];

    motor_init(&motor, &params, 0u);
    while (fgets(line, sizeof(line), stdin) != NULL) {
        double target;
        double dt;

        if (sscanf(line, "params %lf %lf %lf %lf", &params.time_constant_s,
                   &params.max_accel_radps2, &params.max_speed_radps,
                   &params.counts_per_wheel_rad) == 4) {
            motor_init(&motor, &params, 0u);
        } else if (sscanf(line, "step %lf %lf", &target, &dt) == 2) {
            (void)motor_step(&motor, target, dt);
            printf("%016" PRIx64 " %016" PRIx64 " %016" PRIx64 " %" PRId64 "\n",
                   bits_of(motor.velocity_radps), bits_of(motor.angle_rad),
                   bits_of(motor_current_a(&motor)), motor_encoder_counts(&motor));
        } else if (strncmp(line, "reset", 5u) == 0) {
            motor_reset_encoder(&motor);
        }
    }
    return 0;
}
