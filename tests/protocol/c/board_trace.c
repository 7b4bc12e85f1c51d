/*
 * Runs one C board (firmware_proto/c/board/board.c) on a scripted environment, for the trace
 * comparison with the Python reference model (tests/protocol/test_protocol_board_trace.py,
 * which runs mecanum_drive/sim/firmware.py on the same script and compares the output).
 *
 * Script on stdin, one event per line, times T in microseconds:
 *   config NODE FEEDBACK_US STATUS_US TIMEOUT_US DECEL MAX_SPEED MINOR
 *   boot T
 *   read T VELOCITY CURRENT VOLTAGE TEMPERATURE     (what the sensors read from now on)
 *   enc T COUNTS                                    (the encoder count from now on)
 *   cause T BITS                                    (the causes the detectors see from now on)
 *   latch T BITS                                    (a detector latches)
 *   frame T ID HEX                                  (a received frame, stamped T; HEX "-": empty)
 *   step T                                          (the main loop runs at T)
 * Output on stdout, in order:
 *   T tx ID HEX                                     (a frame sent)
 *   T out STATE FAULTS TARGET                       (after boot, latch and step, when any of
 *                                                    them changed; TARGET as the bits of the
 *                                                    double in hex)
 */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "board.h"

typedef struct {
    board_readings_t readings;
    double velocity_radps;
    int32_t counts;
    uint8_t causes;
    uint32_t now_us;
} env_t;

static bool can_send(void *context, uint32_t id, const uint8_t *data, uint8_t length)
{
    env_t *env = (env_t *)context;
    uint8_t i;

    printf("%lu tx %03lx ", (unsigned long)env->now_us, (unsigned long)id);
    for (i = 0u; i < length; i++) {
        printf("%02x", data[i]);
    }
    printf("\n");
    return true;
}

static void motor_output(void *context, double target_radps)
{
    (void)context;
    (void)target_radps;
}

static int32_t encoder_counts(void *context)
{
    return ((env_t *)context)->counts;
}

static double encoder_velocity_radps(void *context)
{
    return ((env_t *)context)->velocity_radps;
}

static void encoder_reset(void *context)
{
    ((env_t *)context)->counts = 0;
}

static void read_sensors(void *context, board_readings_t *readings)
{
    *readings = ((env_t *)context)->readings;
}

static uint8_t fault_causes(void *context)
{
    return ((env_t *)context)->causes;
}

static uint64_t bits_of(double value)
{
    uint64_t bits;

    memcpy(&bits, &value, sizeof(bits));
    return bits;
}

static void report(const board_t *board, uint32_t t, int *last_state, int *last_faults,
                   uint64_t *last_target)
{
    int state = (int)board_state(board);
    int faults = (int)board_faults(board);
    uint64_t target = bits_of(board_target_radps(board));

    if (state != *last_state || faults != *last_faults || target != *last_target) {
        printf("%lu out %d %d %016llx\n", (unsigned long)t, state, faults,
               (unsigned long long)target);
        *last_state = state;
        *last_faults = faults;
        *last_target = target;
    }
}

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

int main(void)
{
    static board_t board;
    env_t env;
    board_hal_t hal;
    board_config_t config;
    char line[256];
    char kind[16];
    int last_state = -1;
    int last_faults = -1;
    uint64_t last_target = 0u;
    unsigned long t;

    memset(&env, 0, sizeof(env));
    hal.context = &env;
    hal.can_send = can_send;
    hal.motor_output = motor_output;
    hal.encoder_counts = encoder_counts;
    hal.encoder_velocity_radps = encoder_velocity_radps;
    hal.encoder_reset = encoder_reset;
    hal.read_sensors = read_sensors;
    hal.fault_causes = fault_causes;
    while (fgets(line, sizeof(line), stdin) != NULL) {
        if (sscanf(line, "%15s %lu", kind, &t) != 2) {
            continue;
        }
        env.now_us = (uint32_t)t;
        if (strcmp(kind, "config") == 0) {
            unsigned node, feedback, status, timeout, minor;
            double decel, max_speed;

            if (sscanf(line, "config %u %u %u %u %lf %lf %u", &node, &feedback, &status,
                       &timeout, &decel, &max_speed, &minor) != 7) {
                fprintf(stderr, "bad config line: %s", line);
                return 2;
            }
            config.feedback_period_us = feedback;
            config.status_period_us = status;
            config.command_timeout_us = timeout;
            config.stop_deceleration_radps2 = decel;
            config.max_speed_radps = max_speed;
            config.firmware_minor = (uint8_t)minor;
            if (board_init(&board, (uint8_t)node, &config, &hal) != BOARD_CONFIG_OK) {
                fprintf(stderr, "board_init refused the configuration\n");
                return 2;
            }
        } else if (strcmp(kind, "boot") == 0) {
            board_boot(&board, (uint32_t)t);
            report(&board, (uint32_t)t, &last_state, &last_faults, &last_target);
        } else if (strcmp(kind, "read") == 0) {
            if (sscanf(line, "read %lu %lf %lf %lf %lf", &t, &env.velocity_radps,
                       &env.readings.motor_current_a, &env.readings.bus_voltage_v,
                       &env.readings.temperature_c) != 5) {
                fprintf(stderr, "bad read line: %s", line);
                return 2;
            }
        } else if (strcmp(kind, "enc") == 0) {
            long counts;

            (void)sscanf(line, "enc %lu %ld", &t, &counts);
            env.counts = (int32_t)counts;
        } else if (strcmp(kind, "cause") == 0) {
            unsigned bits;

            (void)sscanf(line, "cause %lu %u", &t, &bits);
            env.causes = (uint8_t)bits;
        } else if (strcmp(kind, "latch") == 0) {
            unsigned bits;

            (void)sscanf(line, "latch %lu %u", &t, &bits);
            board_latch(&board, (uint8_t)bits);
            report(&board, (uint32_t)t, &last_state, &last_faults, &last_target);
        } else if (strcmp(kind, "frame") == 0) {
            unsigned long id;
            char hex[40];
            uint8_t data[BOARD_MAX_DLC];
            uint8_t length = 0u;
            size_t i;

            if (sscanf(line, "frame %lu %lx %39s", &t, &id, hex) != 3) {
                fprintf(stderr, "bad frame line: %s", line);
                return 2;
            }
            for (i = 0u; hex[0] != '-' && hex[i] != '\0' && hex[i + 1u] != '\0'; i += 2u) {
                if (length < BOARD_MAX_DLC) {
                    data[length] = (uint8_t)(hex_value(hex[i]) * 16 + hex_value(hex[i + 1u]));
                    length++;
                }
            }
            (void)board_rx_push(&board, (uint32_t)t, (uint32_t)id, data, length);
        } else if (strcmp(kind, "step") == 0) {
            board_step(&board, (uint32_t)t);
            report(&board, (uint32_t)t, &last_state, &last_faults, &last_target);
        } else {
            fprintf(stderr, "unknown event: %s", line);
            return 2;
        }
    }
    return 0;
}
