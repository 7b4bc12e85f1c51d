/*
 * The wheel board's logic: every normative rule of firmware_proto/README.md ("Board
 * semantics"), on the generated codec (mecanum.h) and mecanum_e2e.h.  The reference a port
 * starts from; docs/firmware.md is the porting guide.
 *
 * Portable C99, no dynamic memory, no blocking call, no global state (one board_t per board:
 * the host build runs four in one process).  The port provides a small HAL (board_hal_t) and
 * drives the board from two places:
 *
 *   - the CAN receive interrupt calls board_rx_push() with each frame and its receive time
 *     (the only function that may run in an interrupt; it filters the board's ids and queues);
 *   - the main loop calls board_step() with the monotonic microsecond clock, at least every
 *     BOARD_SPEED_LOOP_PERIOD_US (the speed loop's period: the stop ramp steps there).  It
 *     handles the queued frames at their receive times, the command watchdog, the stop ramp
 *     and the cyclic WheelFeedback and WheelStatus frames, in time order; the result does not
 *     depend on how often it is called beyond that.
 *
 * Every other function is for the main loop (or with the receive interrupt masked).
 *
 * Times are uint32_t microseconds of a free-running clock that wraps at 2^32 (71.6 minutes);
 * every comparison is wrap-safe for intervals below 2^31 us (35.8 minutes).
 *
 * Physical values are double in SI units (rad/s, A, V, degC), as the generated codec's
 * _encode() helpers take them, so that the board computes exactly what the Python reference
 * model (mecanum_drive/sim/firmware.py) computes: the trace comparison holds the two to the
 * same frames, byte for byte (tests/protocol/test_protocol_board_trace.py).
 */

#ifndef MECANUM_BOARD_H
#define MECANUM_BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "mecanum_e2e.h"

/* The speed loop's period: the stop ramp steps on this grid from boot [States].  The ramp's
 * step is stop_deceleration_radps2 * BOARD_SPEED_LOOP_PERIOD_S (the same double as the
 * reference model's; 1000 * 1e-6 would not be). */
#define BOARD_SPEED_LOOP_PERIOD_US (1000u)
#define BOARD_SPEED_LOOP_PERIOD_S (0.001)
/* WheelFeedback.SampleTime: one tick in microseconds (the DBC's scale, 5E-05 s) and the number
 * of ticks before it wraps (2^13, its width); test_board.c checks both against the codec. */
#define BOARD_SAMPLE_TIME_LSB_US (50u)
#define BOARD_SAMPLE_TIME_WRAP (8192u)
/* WheelFeedback.Position: a signed 19-bit field (the low 19 bits of the count). */
#define BOARD_POSITION_BITS (19u)
/* Rejected WheelCommand frames in a row that latch BAD_COMMAND_FRAMES [Frame checks]. */
#define BOARD_BAD_FRAMES_IN_A_ROW (3u)
/* Frames the receive queue holds between two board_step() calls (a power of two). */
#define BOARD_RX_QUEUE_LENGTH (16u)
/* Longest CAN payload (classic CAN). */
#define BOARD_MAX_DLC (8u)
/* The ids a board accepts (its acceptance filters), for board_filter_ids(). */
#define BOARD_FILTER_COUNT (3u)

/* The board's states, as WheelStatus.State carries them. */
typedef enum { BOARD_IDLE = 0, BOARD_ARMED = 1, BOARD_FAULT = 2 } board_state_t;

/* Fault bits, in the order of WheelStatus bits 16..22 (bit 0 = FaultOverCurrent). */
#define BOARD_FAULT_OVER_CURRENT (0x01u)
#define BOARD_FAULT_OVER_TEMPERATURE (0x02u)
#define BOARD_FAULT_ENCODER (0x04u)
#define BOARD_FAULT_COMMAND_TIMEOUT (0x08u)
#define BOARD_FAULT_UNDER_VOLTAGE (0x10u)
#define BOARD_FAULT_BAD_COMMAND_FRAMES (0x20u)
#define BOARD_FAULT_ESTOP (0x40u)
#define BOARD_FAULT_ALL (0x7Fu)

/* What the board's sensors read when a status frame is sent. */
typedef struct {
    double bus_voltage_v;
    double motor_current_a; /* positive when driving forwards */
    double temperature_c;   /* the hottest of the board's and the motor's sensors */
} board_readings_t;

/*
 * The hardware abstraction a port implements.  Every function is called from board_step(),
 * board_boot() or board_latch() (main-loop context), never from board_rx_push(); none may
 * block.  context is handed back to every call.
 */
typedef struct {
    void *context;
    /* Queue a frame for sending; false when no transmit mailbox is free (the frame is
     * dropped and counted in tx_dropped: a board never waits for the bus). */
    bool (*can_send)(void *context, uint32_t id, const uint8_t *data, uint8_t length);
    /* The speed the power stage drives the motor towards, rad/s (board sign).  Called with
     * every change: the setpoint of the speed controller, or zero to stop. */
    void (*motor_output)(void *context, double target_radps);
    /* The encoder count since the last encoder_reset(), wrapping modulo 2^32. */
    int32_t (*encoder_counts)(void *context);
    /* The wheel speed measured from the encoder, rad/s (board sign). */
    double (*encoder_velocity_radps)(void *context);
    /* Make the present encoder position count 0 (at boot). */
    void (*encoder_reset)(void *context);
    /* The sensor readings for the status frame. */
    void (*read_sensors)(void *context, board_readings_t *readings);
    /* The faults whose cause the board's detectors see now (BOARD_FAULT_* bits): read at
     * boot and at ClearFaults, where a persisting cause latches again.  A detector that sees
     * a cause appear calls board_latch() itself. */
    uint8_t (*fault_causes)(void *context);
} board_hal_t;

/* The board's configuration (the robot configuration's firmware section). */
typedef struct {
    uint32_t feedback_period_us;     /* WheelFeedback period, > 0 */
    uint32_t status_period_us;       /* WheelStatus period, > 0 */
    uint32_t command_timeout_us;     /* the command watchdog, > 0 */
    double stop_deceleration_radps2; /* the stop ramp, > 0 */
    double max_speed_radps;          /* the board's own clamp on commands, > 0 (may be inf) */
    uint8_t firmware_minor;          /* reported in the status (0..15) */
} board_config_t;

/* The board's counters since its last boot (wrapping). */
typedef struct {
    uint32_t accepted_commands; /* valid WheelCommand frames, any state */
    uint32_t rejected_frames;   /* frames ignored for length, CRC, value or a repeated counter */
    uint32_t skipped_commands;  /* WheelCommand frames missing from counter gaps */
    uint32_t feedback_sent;     /* WheelFeedback frames produced */
    uint32_t status_sent;       /* WheelStatus frames produced */
    uint32_t tx_dropped;        /* frames can_send() refused */
    uint32_t rx_overflows;      /* frames lost to a full receive queue */
} board_stats_t;

/* One received frame, as queued by board_rx_push(). */
typedef struct {
    uint32_t stamp_us;
    uint32_t id;
    uint8_t length;
    uint8_t data[BOARD_MAX_DLC];
} board_rx_frame_t;

typedef enum {
    BOARD_CONFIG_OK = 0,
    BOARD_CONFIG_BAD_NODE_ID,
    BOARD_CONFIG_BAD_PERIOD,
    BOARD_CONFIG_BAD_TIMEOUT,
    BOARD_CONFIG_BAD_DECELERATION,
    BOARD_CONFIG_BAD_MAX_SPEED,
    BOARD_CONFIG_BAD_VERSION,
    BOARD_CONFIG_BAD_HAL
} board_config_status_t;

/* One board.  Opaque to the port: use the functions below. */
typedef struct {
    uint8_t node_id;
    board_config_t config;
    board_hal_t hal;
    uint32_t command_id;

    board_state_t state;
    uint8_t faults;
    double setpoint_radps; /* the commanded speed (clamped); the target follows it while ARMED */
    double target_radps;   /* what the power stage drives towards: setpoint or the stop ramp */
    double output_radps;   /* the last value handed to motor_output() */
    bool limited;
    bool watchdog_running;
    uint32_t watchdog_deadline_us;
    mecanum_counter_checker_t command_checker;
    mecanum_counter_checker_t estop_checker;
    mecanum_counter_checker_t control_checker;
    uint8_t feedback_counter;
    uint8_t status_counter;
    uint8_t reject_streak;
    board_stats_t stats;

    uint32_t now_us; /* the board's time: the last time it was advanced to */
    /* The WheelFeedback sample clock [Cyclic frames from the board]: whole SampleTime ticks
     * since boot, counted from sample_clock_us (ticks are taken off the microsecond clock as
     * they pass, so the 32-bit microsecond wrap never shows); saturates once past one wrap. */
    uint32_t sample_clock_us;
    uint32_t sample_ticks;
    uint32_t next_tick_us;
    uint32_t next_feedback_us;
    uint32_t next_status_us;

    /* Single producer (the receive interrupt), single consumer (board_step()). */
    volatile board_rx_frame_t rx_queue[BOARD_RX_QUEUE_LENGTH];
    volatile uint32_t rx_head;
    volatile uint32_t rx_tail;
    volatile uint32_t rx_overflows;
    volatile bool rx_estop_lost; /* an EStop met a full queue: acted on at the next step */
} board_t;

/* Check the configuration and bind the HAL; the board is off until board_boot(). */
board_config_status_t board_init(board_t *board, uint8_t node_id, const board_config_t *config,
                                 const board_hal_t *hal);

/* Power-up or reset at now_us [Reboot]: IDLE, nothing latched, counters, statistics and the
 * encoder at 0, the feedback and status schedules from now_us (both due at once); a fault
 * whose cause persists latches again.  Empties the receive queue. */
void board_boot(board_t *board, uint32_t now_us);

/* The receive interrupt: a frame on the bus at stamp_us.  Keeps the board's ids (EStop,
 * BoardControl, its WheelCommand) and drops the others; returns true when queued.  A full
 * queue drops the frame and counts it (an EStop is still acted on at the next step). */
bool board_rx_push(board_t *board, uint32_t stamp_us, uint32_t id, const uint8_t *data,
                   uint8_t length);

/* The main loop: advance to now_us (not before the board's time), handling every queued
 * frame at its receive time and every timer at its own time, in order. */
void board_step(board_t *board, uint32_t now_us);

/* A detector saw a fault (BOARD_FAULT_* bits): it latches until ClearFaults, the board enters
 * FAULT and stops, at once for ESTOP and OVER_CURRENT, by the stop ramp otherwise [Faults]. */
void board_latch(board_t *board, uint8_t faults);

/* The ids the board's acceptance filters must pass (exact match), for the CAN peripheral. */
void board_filter_ids(uint8_t node_id, uint32_t ids[BOARD_FILTER_COUNT]);

/* A physical value saturated to what a signal can carry: [minimum, maximum], NaN -> 0. */
double board_saturate(double value, double minimum, double maximum);

/* An encoder count as WheelFeedback.Position carries it: its low BOARD_POSITION_BITS bits, read
 * as two's complement (the count modulo 2^19, in -2^18..2^18-1). */
int32_t board_wrap_position(int32_t counts);

board_state_t board_state(const board_t *board);
uint8_t board_faults(const board_t *board);
double board_target_radps(const board_t *board);
board_stats_t board_stats(const board_t *board);

#endif
