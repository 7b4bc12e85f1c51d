/*
 * A minimal Cortex-M4F image of the board logic, for its size (tests/protocol/
 * test_protocol_board_target.py links it with newlib-nano and prints text/data/bss).
 *
 * The HAL is stubs (no peripheral is touched): what is measured is board.c with the generated
 * codec and the C library parts they pull in (the soft double arithmetic, round()), as a port
 * would link them.  A real port replaces this file with its own main(), HAL, CAN receive
 * interrupt and timer (docs/firmware.md).
 */

#include "board.h"

static board_t board;
static volatile uint32_t fake_clock_us;
static volatile uint32_t sink;

static bool can_send(void *context, uint32_t id, const uint8_t *data, uint8_t length)
{
    (void)context;
    sink = id + data[0] + length;
    return true;
}

static void motor_output(void *context, double target_radps)
{
    (void)context;
    sink = (uint32_t)(target_radps > 0.0);
}

static int32_t encoder_counts(void *context)
{
    (void)context;
    return (int32_t)sink;
}

static double encoder_velocity_radps(void *context)
{
    (void)context;
    return (double)sink;
}

static void encoder_reset(void *context)
{
    (void)context;
}

static void read_sensors(void *context, board_readings_t *readings)
{
    (void)context;
    readings->bus_voltage_v = 24.0;
    readings->motor_current_a = (double)sink;
    readings->temperature_c = 35.0;
}

static uint8_t fault_causes(void *context)
{
    (void)context;
    return 0u;
}

/* What the CAN receive interrupt handler of a port does. */
void can_rx_irq_handler(void);
void can_rx_irq_handler(void)
{
    static const uint8_t data[4] = {0u, 0u, 0u, 0u};

    (void)board_rx_push(&board, fake_clock_us, 0x022u, data, 4u);
}

int main(void)
{
    static const board_config_t config = {10000u, 100000u, 100000u, 100.0, 25.0, 0u};
    board_hal_t hal;

    hal.context = 0;
    hal.can_send = can_send;
    hal.motor_output = motor_output;
    hal.encoder_counts = encoder_counts;
    hal.encoder_velocity_radps = encoder_velocity_radps;
    hal.encoder_reset = encoder_reset;
    hal.read_sensors = read_sensors;
    hal.fault_causes = fault_causes;
    if (board_init(&board, 2u, &config, &hal) != BOARD_CONFIG_OK) {
        return 1;
    }
    board_boot(&board, fake_clock_us);
    for (;;) {
        board_step(&board, fake_clock_us);
    }
}
