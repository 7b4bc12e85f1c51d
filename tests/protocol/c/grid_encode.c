/*
 * Encodes physical values with the generated C codec, for tests/protocol/test_protocol_rounding.py.
 *
 * Reads lines "SIGNAL VALUE" from stdin (SIGNAL: 0 VelocitySetpoint, 1 BusVoltage,
 * 2 MotorCurrent, 3 Temperature, 4 Velocity, 5 YawRate, 6 SampleTime; VALUE as printed by Python's repr())
 * and prints, per line, the frame in hex: the signal's message with every other signal as the
 * test's template, packed and protected (CRC) exactly as a board or host would send it.
 */

#include <stdio.h>
#include <stdlib.h>

#include "mecanum.h"
#include "mecanum_e2e.h"
#include "mecanum_protocol.h"

static void print_frame(const uint8_t *data, int length)
{
    int i;

    for (i = 0; i < length; i++) {
        printf(i == 0 ? "%02x" : " %02x", data[i]);
    }
    printf("\n");
}

int main(void)
{
    int signal;
    char text[64];

    while (scanf("%d %63s", &signal, text) == 2) {
        double value = strtod(text, NULL);
        uint8_t data[8];
        int length = -1;

        if (signal == 0) {
            struct mecanum_wheel_command_t cmd;

            mecanum_wheel_command_init(&cmd);
            cmd.mode = MECANUM_WHEEL_COMMAND_MODE_VELOCITY_CHOICE;
            cmd.velocity_setpoint = mecanum_wheel_command_velocity_setpoint_encode(value);
            length = mecanum_wheel_command_pack(data, &cmd, sizeof(data));
            mecanum_e2e_protect(MECANUM_WHEEL_COMMAND_FRAME_ID, data, 4u, 0u);
        } else if (signal >= 1 && signal <= 3) {
            struct mecanum_wheel_status_t st;

            mecanum_wheel_status_init(&st);
            st.bus_voltage = mecanum_wheel_status_bus_voltage_encode(24.0);
            st.temperature = mecanum_wheel_status_temperature_encode(25.0);
            st.firmware_major = 1u;
            if (signal == 1) {
                st.bus_voltage = mecanum_wheel_status_bus_voltage_encode(value);
            } else if (signal == 2) {
                st.motor_current = mecanum_wheel_status_motor_current_encode(value);
            } else {
                st.temperature = mecanum_wheel_status_temperature_encode(value);
            }
            length = mecanum_wheel_status_pack(data, &st, sizeof(data));
            mecanum_e2e_protect(MECANUM_WHEEL_STATUS_FRAME_ID, data, 8u, 0u);
        } else if (signal == 4 || signal == 6) {
            struct mecanum_wheel_feedback_t fb;

            mecanum_wheel_feedback_init(&fb);
            if (signal == 4) {
                fb.velocity = mecanum_wheel_feedback_velocity_encode(value);
            } else {
                fb.sample_time = mecanum_wheel_feedback_sample_time_encode(value);
            }
            length = mecanum_wheel_feedback_pack(data, &fb, sizeof(data));
            mecanum_e2e_protect(MECANUM_WHEEL_FEEDBACK_FRAME_ID, data, 8u, 0u);
        } else if (signal == 5) {
            struct mecanum_imu_yaw_rate_t imu;

            mecanum_imu_yaw_rate_init(&imu);
            imu.valid = 1u;
            imu.yaw_rate = mecanum_imu_yaw_rate_yaw_rate_encode(value);
            length = mecanum_imu_yaw_rate_pack(data, &imu, sizeof(data));
            mecanum_e2e_protect(MECANUM_IMU_YAW_RATE_FRAME_ID, data, 4u, 0u);
        }
        if (length < 0) {
            fprintf(stderr, "grid_encode: cannot encode signal %d value %s\n", signal, text);
            return 1;
        }
        print_frame(data, length);
    }

    return 0;
}
