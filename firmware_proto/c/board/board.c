/*
 * The wheel board's logic (board.h).  Each rule names the firmware_proto/README.md section
 * it implements in brackets, as mecanum_drive/sim/firmware.py (the Python reference model)
 * does; where the README is silent this file does what the model does (docs/sim.md lists it).
 */

#include "board.h"

#include <math.h>
#include <string.h>

#include "mecanum.h"
#include "mecanum_protocol.h"

#define COUNTER_MASK ((uint8_t)(MECANUM_COUNTER_MODULUS - 1u))
#define RX_MASK (BOARD_RX_QUEUE_LENGTH - 1u)
/* Faults that stop the motor at once instead of by the stop ramp [Faults]. */
#define IMMEDIATE_STOP (BOARD_FAULT_ESTOP | BOARD_FAULT_OVER_CURRENT)
/* Half the clock's range: the longest interval the wrap-safe comparisons order correctly. */
#define HALF_RANGE_US (0x80000000u)

#if (BOARD_RX_QUEUE_LENGTH & (BOARD_RX_QUEUE_LENGTH - 1u)) != 0u
#error "BOARD_RX_QUEUE_LENGTH must be a power of two"
#endif

/* ------------------------------------------------------------------------------------------ */
/* Time                                                                                       */
/* ------------------------------------------------------------------------------------------ */

/* True when time a is at or before time b (wrap-safe). */
static bool at_or_before(uint32_t a, uint32_t b)
{
    return (uint32_t)(b - a) < HALF_RANGE_US;
}

/* ------------------------------------------------------------------------------------------ */
/* Helpers                                                                                    */
/* ------------------------------------------------------------------------------------------ */

int32_t board_wrap_position(int32_t counts)
{
    uint32_t modulus = 1u << BOARD_POSITION_BITS;
    uint32_t low = (uint32_t)counts & (modulus - 1u); /* modulo 2^19, well defined on uint32 */

    /* the upper half of the modulus is the negative half of the signed field */
    return low >= (modulus >> 1) ? (int32_t)low - (int32_t)modulus : (int32_t)low;
}

double board_saturate(double value, double minimum, double maximum)
{
    if (value != value) { /* NaN: a broken sensor reads as zero, never as a huge value */
        return 0.0;
    }
    if (value < minimum) {
        return minimum;
    }
    if (value > maximum) {
        return maximum;
    }
    return value;
}

/* WheelCommand.VelocitySetpoint in rad/s as the Python codec decodes it: raw divided by the
 * inverse of the DBC's scale (1000), the double nearest to the decimal value.  The generated
 * _decode() multiplies by 0.001 instead, which may differ in the last bit: the clamp to the
 * board's maximum speed (and the Limited bit) must come out as the reference model's. */
static double setpoint_radps(int16_t raw)
{
    double inverse = round(1.0 / mecanum_wheel_command_velocity_setpoint_decode(1));

    return (double)raw / inverse;
}

static void output_target(board_t *board)
{
    if (board->target_radps != board->output_radps) {
        board->output_radps = board->target_radps;
        board->hal.motor_output(board->hal.context, board->target_radps);
    }
}

static void send(board_t *board, uint32_t id, uint8_t *data, uint8_t length)
{
    mecanum_e2e_protect(id, data, length, 0u);
    if (!board->hal.can_send(board->hal.context, id, data, length)) {
        board->stats.tx_dropped++;
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Faults [Faults]                                                                            */
/* ------------------------------------------------------------------------------------------ */

static void latch(board_t *board, uint8_t faults)
{
    board->faults = (uint8_t)(board->faults | (faults & BOARD_FAULT_ALL));
    board->state = BOARD_FAULT;
    board->setpoint_radps = 0.0;
    board->watchdog_running = false;
    if ((faults & IMMEDIATE_STOP) != 0u) {
        board->target_radps = 0.0;
    }
}

static void latch_persisting_causes(board_t *board)
{
    uint8_t causes = (uint8_t)(board->hal.fault_causes(board->hal.context) & BOARD_FAULT_ALL);

    if (causes != 0u) {
        latch(board, causes);
    }
}

void board_latch(board_t *board, uint8_t faults)
{
    if ((faults & BOARD_FAULT_ALL) == 0u) {
        return;
    }
    latch(board, faults);
    output_target(board);
}

/* [Frame checks] a rejected frame is counted; three rejected WheelCommand frames in a row latch
 * BAD_COMMAND_FRAMES.  Bad BoardControl and EStop frames do not count towards the three (the
 * README defines them for WheelCommand). */
static void reject(board_t *board, bool command)
{
    board->stats.rejected_frames++;
    if (command) {
        if (board->reject_streak < BOARD_BAD_FRAMES_IN_A_ROW) {
            board->reject_streak++;
        }
        if (board->reject_streak >= BOARD_BAD_FRAMES_IN_A_ROW) {
            latch(board, BOARD_FAULT_BAD_COMMAND_FRAMES);
        }
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Frames from the host [Commands from the host], [Frame checks], [E-stop]                     */
/* ------------------------------------------------------------------------------------------ */

/* [E-stop] target zero at once, latch ESTOP, FAULT; acted on even with a bad length, CRC or a
 * repeated counter (the bad frame is still counted). */
static void on_estop(board_t *board, const uint8_t *data, uint8_t length)
{
    struct mecanum_e_stop_t msg;

    if (length != MECANUM_E_STOP_LENGTH ||
        !mecanum_e2e_check(MECANUM_E_STOP_FRAME_ID, data, length, MECANUM_E_STOP_CRC_BYTE) ||
        mecanum_e_stop_unpack(&msg, data, length) != 0) {
        reject(board, false);
    } else if (mecanum_counter_check(&board->estop_checker, msg.counter, NULL) ==
               MECANUM_COUNTER_REPEATED) {
        reject(board, false);
    }
    latch(board, BOARD_FAULT_ESTOP); /* stopping is always the safe side */
}

/* [Frame checks] accepted only with the right length, CRC, defined values and a new alive
 * counter (a skip is accepted and counted); [Commands from the host] in ARMED, VELOCITY sets
 * the target (clamped to the board's maximum speed), HOLD zero; in IDLE or FAULT a valid
 * command only counts; [Command timeout] each valid command in ARMED restarts the watchdog. */
static void on_command(board_t *board, uint32_t stamp_us, const uint8_t *data, uint8_t length)
{
    struct mecanum_wheel_command_t msg;
    uint8_t skipped = 0u;
    double limit = board->config.max_speed_radps;

    if (length != MECANUM_WHEEL_COMMAND_LENGTH ||
        !mecanum_e2e_check(board->command_id, data, length, MECANUM_WHEEL_COMMAND_CRC_BYTE) ||
        mecanum_wheel_command_unpack(&msg, data, length) != 0 ||
        !mecanum_wheel_command_mode_is_in_range(msg.mode) ||
        !mecanum_wheel_command_velocity_setpoint_is_in_range(msg.velocity_setpoint)) {
        reject(board, true);
        return;
    }
    if (mecanum_counter_check(&board->command_checker, msg.counter, &skipped) ==
        MECANUM_COUNTER_REPEATED) {
        reject(board, true); /* a stuck sender must not keep the motor running */
        return;
    }
    board->reject_streak = 0u;
    board->stats.accepted_commands++;
    board->stats.skipped_commands += skipped;
    if (board->state != BOARD_ARMED) {
        return;
    }
    board->watchdog_deadline_us = stamp_us + board->config.command_timeout_us;
    board->watchdog_running = true;
    if (msg.mode == MECANUM_WHEEL_COMMAND_MODE_VELOCITY_CHOICE) {
        double velocity = setpoint_radps(msg.velocity_setpoint);

        board->setpoint_radps = board_saturate(velocity, -limit, limit);
        board->limited = fabs(velocity) > limit;
    } else {
        board->setpoint_radps = 0.0;
        board->limited = false;
    }
    board->target_radps = board->setpoint_radps;
}

/* [Commands from the host] Arm, Disarm, ClearFaults for this board or all, after the frame
 * checks (one counter sequence for every board, whichever board a frame addresses). */
static void on_control(board_t *board, uint32_t stamp_us, const uint8_t *data, uint8_t length)
{
    struct mecanum_board_control_t msg;

    if (length != MECANUM_BOARD_CONTROL_LENGTH ||
        !mecanum_e2e_check(MECANUM_BOARD_CONTROL_FRAME_ID, data, length,
                           MECANUM_BOARD_CONTROL_CRC_BYTE) ||
        mecanum_board_control_unpack(&msg, data, length) != 0 ||
        !mecanum_board_control_action_is_in_range(msg.action) ||
        !mecanum_board_control_target_node_is_in_range(msg.target_node) ||
        (msg.all_boards != 0u && msg.target_node != 0u)) {
        reject(board, false);
        return;
    }
    if (mecanum_counter_check(&board->control_checker, msg.counter, NULL) ==
        MECANUM_COUNTER_REPEATED) {
        reject(board, false);
        return;
    }
    if (msg.all_boards == 0u && msg.target_node != board->node_id) {
        return; /* another board's */
    }
    switch (msg.action) {
    case MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE:
        /* IDLE -> ARMED when nothing is latched (ARMED: unchanged, idempotent); the watchdog
         * starts now; the first command after arming is accepted with any counter. */
        if (board->state == BOARD_IDLE && board->faults == 0u) {
            board->state = BOARD_ARMED;
            board->setpoint_radps = 0.0;
            board->target_radps = 0.0;
            mecanum_counter_reset(&board->command_checker);
            board->watchdog_deadline_us = stamp_us + board->config.command_timeout_us;
            board->watchdog_running = true;
        }
        break;
    case MECANUM_BOARD_CONTROL_ACTION_DISARM_CHOICE:
        /* ARMED -> IDLE; the stop ramp takes the target down. */
        if (board->state == BOARD_ARMED) {
            board->state = BOARD_IDLE;
            board->setpoint_radps = 0.0;
            board->watchdog_running = false;
        }
        break;
    default: /* CLEAR_FAULTS (the range check above leaves nothing else) */
        /* Clears every latch, the e-stop's too; FAULT -> IDLE, never straight to ARMED; the
         * first command after it takes any counter; a persisting cause latches again. */
        board->faults = 0u;
        board->reject_streak = 0u;
        mecanum_counter_reset(&board->command_checker);
        if (board->state == BOARD_FAULT) {
            board->state = BOARD_IDLE;
        }
        latch_persisting_causes(board);
        break;
    }
}

static void on_frame(board_t *board, uint32_t stamp_us, uint32_t id, const uint8_t *data,
                     uint8_t length)
{
    if (id == MECANUM_E_STOP_FRAME_ID) {
        on_estop(board, data, length);
    } else if (id == board->command_id) {
        on_command(board, stamp_us, data, length);
    } else if (id == MECANUM_BOARD_CONTROL_FRAME_ID) {
        on_control(board, stamp_us, data, length);
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Cyclic frames [Cyclic frames from the board]                                               */
/* ------------------------------------------------------------------------------------------ */

/* The sample clock at now_us, in SampleTime ticks since boot (saturating at the first
 * value past one wrap: all the board needs is the tick modulo the wrap and whether it wrapped). */
static uint32_t sample_clock_ticks(board_t *board)
{
    uint32_t elapsed = (board->now_us - board->sample_clock_us) / BOARD_SAMPLE_TIME_LSB_US;

    board->sample_clock_us += elapsed * BOARD_SAMPLE_TIME_LSB_US;
    board->sample_ticks += elapsed;
    if (board->sample_ticks > BOARD_SAMPLE_TIME_WRAP) {
        /* keep the phase, stop counting: one wrap is all the Restarted bit needs */
        board->sample_ticks = BOARD_SAMPLE_TIME_WRAP + (board->sample_ticks % BOARD_SAMPLE_TIME_WRAP);
    }
    return board->sample_ticks;
}

/* Encoder position (wrapping to 19 bits) and the time it was latched, measured speed
 * (saturating), state bits. */
static void send_feedback(board_t *board)
{
    struct mecanum_wheel_feedback_t msg;
    uint8_t data[MECANUM_WHEEL_FEEDBACK_LENGTH];
    uint32_t id = MECANUM_FRAME_ID(MECANUM_WHEEL_FEEDBACK_FRAME_ID, board->node_id);
    double velocity = board->hal.encoder_velocity_radps(board->hal.context);
    uint32_t ticks;

    (void)mecanum_wheel_feedback_init(&msg);
    msg.counter = mecanum_counter_next(&board->feedback_counter);
    msg.armed = board->state == BOARD_ARMED ? 1u : 0u;
    msg.faulted = board->state == BOARD_FAULT ? 1u : 0u;
    msg.limited = (board->limited && board->state == BOARD_ARMED) ? 1u : 0u;
    velocity = board_saturate(
        velocity, mecanum_wheel_feedback_velocity_decode(MECANUM_WHEEL_FEEDBACK_VELOCITY_RAW_MIN),
        mecanum_wheel_feedback_velocity_decode(MECANUM_WHEEL_FEEDBACK_VELOCITY_RAW_MAX));
    msg.velocity = mecanum_wheel_feedback_velocity_encode(velocity);
    /* The position and its time are latched together: the encoder read, then the clock. */
    msg.position = board_wrap_position(board->hal.encoder_counts(board->hal.context));
    ticks = sample_clock_ticks(board);
    msg.sample_time = (uint16_t)(ticks % BOARD_SAMPLE_TIME_WRAP);
    msg.restarted = ticks < BOARD_SAMPLE_TIME_WRAP ? 1u : 0u;
    (void)mecanum_wheel_feedback_pack(data, &msg, sizeof(data));
    board->stats.feedback_sent++;
    send(board, id, data, (uint8_t)sizeof(data));
}

/* The heartbeat: state, latches, readings (saturating), version, rejected frames. */
static void send_status(board_t *board)
{
    struct mecanum_wheel_status_t msg;
    board_readings_t readings;
    uint8_t data[MECANUM_WHEEL_STATUS_LENGTH];
    uint32_t id = MECANUM_FRAME_ID(MECANUM_WHEEL_STATUS_FRAME_ID, board->node_id);
    uint8_t f = board->faults;
    double value;

    board->hal.read_sensors(board->hal.context, &readings);
    (void)mecanum_wheel_status_init(&msg);
    msg.counter = mecanum_counter_next(&board->status_counter);
    msg.state = (uint8_t)board->state;
    msg.fault_over_current = (f & BOARD_FAULT_OVER_CURRENT) != 0u ? 1u : 0u;
    msg.fault_over_temperature = (f & BOARD_FAULT_OVER_TEMPERATURE) != 0u ? 1u : 0u;
    msg.fault_encoder = (f & BOARD_FAULT_ENCODER) != 0u ? 1u : 0u;
    msg.fault_command_timeout = (f & BOARD_FAULT_COMMAND_TIMEOUT) != 0u ? 1u : 0u;
    msg.fault_under_voltage = (f & BOARD_FAULT_UNDER_VOLTAGE) != 0u ? 1u : 0u;
    msg.fault_bad_command_frames = (f & BOARD_FAULT_BAD_COMMAND_FRAMES) != 0u ? 1u : 0u;
    msg.fault_e_stop = (f & BOARD_FAULT_ESTOP) != 0u ? 1u : 0u;
    msg.rejected_frames = (uint8_t)(board->stats.rejected_frames & 0xFFu); /* modulo 256 */
    value = board_saturate(
        readings.bus_voltage_v,
        mecanum_wheel_status_bus_voltage_decode(MECANUM_WHEEL_STATUS_BUS_VOLTAGE_RAW_MIN),
        mecanum_wheel_status_bus_voltage_decode(MECANUM_WHEEL_STATUS_BUS_VOLTAGE_RAW_MAX));
    msg.bus_voltage = mecanum_wheel_status_bus_voltage_encode(value);
    value = board_saturate(
        readings.motor_current_a,
        mecanum_wheel_status_motor_current_decode(MECANUM_WHEEL_STATUS_MOTOR_CURRENT_RAW_MIN),
        mecanum_wheel_status_motor_current_decode(MECANUM_WHEEL_STATUS_MOTOR_CURRENT_RAW_MAX));
    msg.motor_current = mecanum_wheel_status_motor_current_encode(value);
    value = board_saturate(
        readings.temperature_c,
        mecanum_wheel_status_temperature_decode(MECANUM_WHEEL_STATUS_TEMPERATURE_RAW_MIN),
        mecanum_wheel_status_temperature_decode(MECANUM_WHEEL_STATUS_TEMPERATURE_RAW_MAX));
    msg.temperature = mecanum_wheel_status_temperature_encode(value);
    msg.firmware_major = (uint8_t)MECANUM_PROTOCOL_VERSION;
    msg.firmware_minor = board->config.firmware_minor;
    (void)mecanum_wheel_status_pack(data, &msg, sizeof(data));
    board->stats.status_sent++;
    send(board, id, data, (uint8_t)sizeof(data));
}

/* ------------------------------------------------------------------------------------------ */
/* Timers, in time order                                                                      */
/* ------------------------------------------------------------------------------------------ */

/* One tick of the speed loop: while the stop ramp runs (not ARMED, the target not zero) the
 * target steps down by stop_deceleration * the period towards zero [States], [Faults]. */
static void speed_tick(board_t *board)
{
    double decrement = board->config.stop_deceleration_radps2 * BOARD_SPEED_LOOP_PERIOD_S;

    if (board->state == BOARD_ARMED || board->target_radps == 0.0) {
        return;
    }
    if (fabs(board->target_radps) <= decrement) {
        board->target_radps = 0.0;
    } else {
        board->target_radps -= copysign(decrement, board->target_radps);
    }
}

/* The earliest timer: the speed loop's tick, the watchdog (while ARMED), the feedback and the
 * status slots, on absolute schedules from boot (next += period: the phase never drifts). */
static uint32_t next_timer(const board_t *board)
{
    uint32_t soonest = board->next_tick_us;

    if (board->state == BOARD_ARMED && board->watchdog_running &&
        at_or_before(board->watchdog_deadline_us, soonest)) {
        soonest = board->watchdog_deadline_us;
    }
    if (at_or_before(board->next_feedback_us, soonest)) {
        soonest = board->next_feedback_us;
    }
    if (at_or_before(board->next_status_us, soonest)) {
        soonest = board->next_status_us;
    }
    return soonest;
}

/* Fire every timer due at or before t, each at its own time, in the order the reference model
 * fires them at one instant: the speed tick, the watchdog, the feedback, the status. */
static void advance(board_t *board, uint32_t t)
{
    uint32_t at = next_timer(board);

    while (at_or_before(at, t)) {
        board->now_us = at;
        if (board->next_tick_us == at) {
            speed_tick(board);
            board->next_tick_us += BOARD_SPEED_LOOP_PERIOD_US;
        }
        /* [Command timeout] ARMED and no valid command for the timeout: latch (the ramp takes
         * the target to zero). */
        if (board->state == BOARD_ARMED && board->watchdog_running &&
            board->watchdog_deadline_us == at) {
            latch(board, BOARD_FAULT_COMMAND_TIMEOUT);
        }
        /* [Cyclic frames from the board] in every state. */
        if (board->next_feedback_us == at) {
            send_feedback(board);
            board->next_feedback_us += board->config.feedback_period_us;
        }
        if (board->next_status_us == at) {
            send_status(board);
            board->next_status_us += board->config.status_period_us;
        }
        output_target(board);
        at = next_timer(board);
    }
    if (at_or_before(board->now_us, t)) {
        board->now_us = t;
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Public functions                                                                           */
/* ------------------------------------------------------------------------------------------ */

static bool period_ok(uint32_t period_us)
{
    return period_us > 0u && period_us < HALF_RANGE_US;
}

board_config_status_t board_init(board_t *board, uint8_t node_id, const board_config_t *config,
                                 const board_hal_t *hal)
{
    memset(board, 0, sizeof(*board));
    if (node_id > MECANUM_NODE_ID_MAX) {
        return BOARD_CONFIG_BAD_NODE_ID;
    }
    if (!period_ok(config->feedback_period_us) || !period_ok(config->status_period_us)) {
        return BOARD_CONFIG_BAD_PERIOD;
    }
    if (!period_ok(config->command_timeout_us)) {
        return BOARD_CONFIG_BAD_TIMEOUT;
    }
    /* (Written so that NaN fails each check.) */
    if (!(config->stop_deceleration_radps2 > 0.0) ||
        !(config->stop_deceleration_radps2 <= 1e9)) {
        return BOARD_CONFIG_BAD_DECELERATION;
    }
    if (!(config->max_speed_radps > 0.0)) {
        return BOARD_CONFIG_BAD_MAX_SPEED;
    }
    if (config->firmware_minor >= MECANUM_COUNTER_MODULUS) {
        return BOARD_CONFIG_BAD_VERSION;
    }
    if (hal->can_send == NULL || hal->motor_output == NULL || hal->encoder_counts == NULL ||
        hal->encoder_velocity_radps == NULL || hal->encoder_reset == NULL ||
        hal->read_sensors == NULL || hal->fault_causes == NULL) {
        return BOARD_CONFIG_BAD_HAL;
    }
    board->node_id = node_id;
    board->config = *config;
    board->hal = *hal;
    board->command_id = MECANUM_FRAME_ID(MECANUM_WHEEL_COMMAND_FRAME_ID, node_id);
    board->state = BOARD_IDLE;
    return BOARD_CONFIG_OK;
}

void board_boot(board_t *board, uint32_t now_us)
{
    board->state = BOARD_IDLE;
    board->faults = 0u;
    board->setpoint_radps = 0.0;
    board->target_radps = 0.0;
    board->limited = false;
    board->watchdog_running = false;
    board->watchdog_deadline_us = now_us;
    mecanum_counter_reset(&board->command_checker);
    mecanum_counter_reset(&board->estop_checker);
    mecanum_counter_reset(&board->control_checker);
    board->feedback_counter = 0u;
    board->status_counter = 0u;
    board->reject_streak = 0u;
    memset(&board->stats, 0, sizeof(board->stats));
    board->now_us = now_us;
    board->sample_clock_us = now_us; /* the sample clock restarts at 0 at every boot */
    board->sample_ticks = 0u;
    board->next_tick_us = now_us + BOARD_SPEED_LOOP_PERIOD_US;
    board->next_feedback_us = now_us; /* both frames due at once */
    board->next_status_us = now_us;
    board->rx_tail = board->rx_head;
    board->rx_overflows = 0u;
    board->rx_estop_lost = false;
    board->hal.encoder_reset(board->hal.context);
    board->output_radps = 0.0;
    board->hal.motor_output(board->hal.context, 0.0);
    latch_persisting_causes(board);
}

bool board_rx_push(board_t *board, uint32_t stamp_us, uint32_t id, const uint8_t *data,
                   uint8_t length)
{
    uint32_t head = board->rx_head;
    volatile board_rx_frame_t *slot;
    uint8_t i;

    if (id != MECANUM_E_STOP_FRAME_ID && id != MECANUM_BOARD_CONTROL_FRAME_ID &&
        id != board->command_id) {
        return false; /* not this board's: what the acceptance filters would drop */
    }
    if ((uint32_t)(head - board->rx_tail) >= BOARD_RX_QUEUE_LENGTH) {
        board->rx_overflows++;
        if (id == MECANUM_E_STOP_FRAME_ID) {
            board->rx_estop_lost = true;
        }
        return false;
    }
    slot = &board->rx_queue[head & RX_MASK];
    slot->stamp_us = stamp_us;
    slot->id = id;
    slot->length = length > BOARD_MAX_DLC ? (uint8_t)BOARD_MAX_DLC : length;
    for (i = 0u; i < slot->length; i++) {
        slot->data[i] = data[i];
    }
    /* Published last: the main loop reads the slot only after it sees the new head. */
    board->rx_head = head + 1u;
    return true;
}

void board_step(board_t *board, uint32_t now_us)
{
    board_rx_frame_t frame;
    uint32_t tail = board->rx_tail;
    uint8_t i;

    if (!at_or_before(board->now_us, now_us)) {
        now_us = board->now_us; /* the board's time never goes back */
    }
    while (tail != board->rx_head) {
        volatile board_rx_frame_t *slot = &board->rx_queue[tail & RX_MASK];

        frame.stamp_us = slot->stamp_us;
        frame.id = slot->id;
        frame.length = slot->length;
        for (i = 0u; i < frame.length; i++) {
            frame.data[i] = slot->data[i];
        }
        tail++;
        board->rx_tail = tail; /* the slot is free again */
        /* At its time on the bus, as the receive interrupt stamped it (never before what the
         * board has already done, never after now): a late main loop must not make the
         * watchdog see a gap the bus never had. */
        if (!at_or_before(board->now_us, frame.stamp_us)) {
            frame.stamp_us = board->now_us;
        }
        if (!at_or_before(frame.stamp_us, now_us)) {
            frame.stamp_us = now_us;
        }
        advance(board, frame.stamp_us);
        on_frame(board, frame.stamp_us, frame.id, frame.data, frame.length);
        output_target(board);
    }
    if (board->rx_estop_lost) {
        board->rx_estop_lost = false;
        latch(board, BOARD_FAULT_ESTOP);
    }
    board->stats.rx_overflows = board->rx_overflows;
    advance(board, now_us);
    output_target(board);
}

void board_filter_ids(uint8_t node_id, uint32_t ids[BOARD_FILTER_COUNT])
{
    ids[0] = MECANUM_E_STOP_FRAME_ID;
    ids[1] = MECANUM_BOARD_CONTROL_FRAME_ID;
    ids[2] = MECANUM_FRAME_ID(MECANUM_WHEEL_COMMAND_FRAME_ID, node_id);
}

board_state_t board_state(const board_t *board)
{
    return board->state;
}

uint8_t board_faults(const board_t *board)
{
    return board->faults;
}

double board_target_radps(const board_t *board)
{
    return board->target_radps;
}

board_stats_t board_stats(const board_t *board)
{
    return board->stats;
}
