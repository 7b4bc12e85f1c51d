/*
 * The board logic's tests: one case per normative rule of firmware_proto/README.md ("Board
 * semantics"), named after its section, on a fake HAL that records every frame sent.
 *
 * Build (tests/protocol/test_protocol_board_c.py does, once per session):
 *   cc -std=c99 -Wall -Wextra -Werror -Wconversion -pedantic -I.. -I. \
 *       ../mecanum.c ../mecanum_e2e.c board.c test_board.c -lm
 * Run it on a port too (docs/firmware.md, "Running the tests against a port").  Exit status 0
 * when every check passes; one line per failure on stderr; a summary line on stdout.
 */

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "board.h"
#include "mecanum.h"
#include "mecanum_protocol.h"

#define NODE (2u)
#define OTHER_NODE (1u)
#define MS (1000u)
#define MAX_SENT (512u)

static int failures = 0;
static int checks = 0;
static int cases = 0;
static const char *current_case = "";

static void expect(bool ok, const char *what, int line)
{
    checks++;
    if (!ok) {
        failures++;
        fprintf(stderr, "FAIL %s (line %d): %s\n", current_case, line, what);
    }
}

#define EXPECT(condition) expect((condition), #condition, __LINE__)

/* ------------------------------------------------------------------------------------------ */
/* The fake HAL                                                                               */
/* ------------------------------------------------------------------------------------------ */

typedef struct {
    uint32_t id;
    uint8_t length;
    uint8_t data[8];
} sent_t;

typedef struct {
    sent_t sent[MAX_SENT];
    unsigned count;
    bool mailbox_full;
    double output_radps;
    unsigned outputs;
    int32_t counts;
    double velocity_radps;
    board_readings_t readings;
    uint8_t causes;
    unsigned resets;
} fake_t;

static bool fake_send(void *context, uint32_t id, const uint8_t *data, uint8_t length)
{
    fake_t *f = (fake_t *)context;

    if (f->mailbox_full || f->count >= MAX_SENT) {
        return false;
    }
    f->sent[f->count].id = id;
    f->sent[f->count].length = length;
    memcpy(f->sent[f->count].data, data, length);
    f->count++;
    return true;
}

static void fake_output(void *context, double target_radps)
{
    fake_t *f = (fake_t *)context;

    f->output_radps = target_radps;
    f->outputs++;
}

static int32_t fake_counts(void *context)
{
    return ((fake_t *)context)->counts;
}

static double fake_velocity(void *context)
{
    return ((fake_t *)context)->velocity_radps;
}

static void fake_reset(void *context)
{
    fake_t *f = (fake_t *)context;

    f->counts = 0;
    f->resets++;
}

static void fake_sensors(void *context, board_readings_t *readings)
{
    *readings = ((fake_t *)context)->readings;
}

static uint8_t fake_causes(void *context)
{
    return ((fake_t *)context)->causes;
}

static board_t board;
static fake_t fake;
static uint8_t host_command_counter;
static uint8_t host_control_counter;
static uint8_t host_estop_counter;

static const board_config_t CONFIG = {
    10u * MS,  /* feedback */
    100u * MS, /* status */
    100u * MS, /* command timeout */
    100.0,     /* stop deceleration, rad/s^2: 0.1 rad/s per 1 ms tick */
    25.0,      /* maximum speed, rad/s */
    7u         /* firmware minor */
};

static board_hal_t fake_hal(void)
{
    board_hal_t hal;

    hal.context = &fake;
    hal.can_send = fake_send;
    hal.motor_output = fake_output;
    hal.encoder_counts = fake_counts;
    hal.encoder_velocity_radps = fake_velocity;
    hal.encoder_reset = fake_reset;
    hal.read_sensors = fake_sensors;
    hal.fault_causes = fake_causes;
    return hal;
}

/* A new case: a fresh board booted at start_us, the host's counters at 0. */
static void begin(const char *name, uint32_t start_us)
{
    board_hal_t hal = fake_hal();

    cases++;
    current_case = name;
    memset(&fake, 0, sizeof(fake));
    fake.readings.bus_voltage_v = 24.0;
    fake.readings.temperature_c = 35.0;
    host_command_counter = 0u;
    host_control_counter = 0u;
    host_estop_counter = 0u;
    EXPECT(board_init(&board, NODE, &CONFIG, &hal) == BOARD_CONFIG_OK);
    board_boot(&board, start_us);
}

/* ------------------------------------------------------------------------------------------ */
/* Frames from the host                                                                       */
/* ------------------------------------------------------------------------------------------ */

static void deliver(uint32_t t, uint32_t id, const uint8_t *data, uint8_t length)
{
    (void)board_rx_push(&board, t, id, data, length);
    board_step(&board, t);
}

static uint8_t next_counter(uint8_t *counter)
{
    return mecanum_counter_next(counter);
}

static void command_frame(uint8_t node, uint8_t mode, int16_t raw, uint8_t counter,
                          uint8_t data[4])
{
    struct mecanum_wheel_command_t cmd;
    uint32_t id = MECANUM_FRAME_ID(MECANUM_WHEEL_COMMAND_FRAME_ID, node);

    (void)mecanum_wheel_command_init(&cmd);
    cmd.counter = counter;
    cmd.mode = mode;
    cmd.velocity_setpoint = raw;
    (void)mecanum_wheel_command_pack(data, &cmd, 4u);
    mecanum_e2e_protect(id, data, 4u, MECANUM_WHEEL_COMMAND_CRC_BYTE);
}

/* A valid VELOCITY command (raw mrad/s) with the host's next counter, at t. */
static void command(uint32_t t, int16_t mradps)
{
    uint8_t data[4];

    command_frame(NODE, MECANUM_WHEEL_COMMAND_MODE_VELOCITY_CHOICE, mradps,
                  next_counter(&host_command_counter), data);
    deliver(t, MECANUM_FRAME_ID(MECANUM_WHEEL_COMMAND_FRAME_ID, NODE), data, 4u);
}

static void control_frame(uint8_t action, int node, uint8_t counter, uint8_t data[3])
{
    struct mecanum_board_control_t ctl;

    (void)mecanum_board_control_init(&ctl);
    ctl.counter = counter;
    ctl.action = action;
    ctl.target_node = node < 0 ? 0u : (uint8_t)node;
    ctl.all_boards = (uint8_t)(node < 0 ? 1u : 0u);
    (void)mecanum_board_control_pack(data, &ctl, 3u);
    mecanum_e2e_protect(MECANUM_BOARD_CONTROL_FRAME_ID, data, 3u, 0u);
}

/* BoardControl for a node (-1: AllBoards) with the host's next counter, at t. */
static void control(uint32_t t, uint8_t action, int node)
{
    uint8_t data[3];

    control_frame(action, node, next_counter(&host_control_counter), data);
    deliver(t, MECANUM_BOARD_CONTROL_FRAME_ID, data, 3u);
}

static void estop(uint32_t t, bool bad_crc)
{
    struct mecanum_e_stop_t msg;
    uint8_t data[2];

    (void)mecanum_e_stop_init(&msg);
    msg.counter = next_counter(&host_estop_counter);
    (void)mecanum_e_stop_pack(data, &msg, 2u);
    mecanum_e2e_protect(MECANUM_E_STOP_FRAME_ID, data, 2u, 0u);
    if (bad_crc) {
        data[0] ^= 0x5Au;
    }
    deliver(t, MECANUM_E_STOP_FRAME_ID, data, 2u);
}

/* Arm at t and send a first command: ARMED at the given speed. */
static void arm_and_drive(uint32_t t, int16_t mradps)
{
    control(t, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, (int)NODE);
    command(t + MS, mradps);
}

/* ------------------------------------------------------------------------------------------ */
/* Frames from the board                                                                      */
/* ------------------------------------------------------------------------------------------ */

/* The last frame sent with this id, or NULL. */
static const sent_t *last_sent(uint32_t id)
{
    unsigned i;

    for (i = fake.count; i > 0u; i--) {
        if (fake.sent[i - 1u].id == id) {
            return &fake.sent[i - 1u];
        }
    }
    return NULL;
}

static unsigned count_sent(uint32_t id)
{
    unsigned i;
    unsigned n = 0u;

    for (i = 0u; i < fake.count; i++) {
        n += fake.sent[i].id == id ? 1u : 0u;
    }
    return n;
}

static bool last_status(struct mecanum_wheel_status_t *st)
{
    uint32_t id = MECANUM_FRAME_ID(MECANUM_WHEEL_STATUS_FRAME_ID, NODE);
    const sent_t *s = last_sent(id);

    return s != NULL && s->length == MECANUM_WHEEL_STATUS_LENGTH &&
           mecanum_e2e_check(id, s->data, s->length, 0u) &&
           mecanum_wheel_status_unpack(st, s->data, s->length) == 0;
}

static bool last_feedback(struct mecanum_wheel_feedback_t *fb)
{
    uint32_t id = MECANUM_FRAME_ID(MECANUM_WHEEL_FEEDBACK_FRAME_ID, NODE);
    const sent_t *s = last_sent(id);

    return s != NULL && s->length == MECANUM_WHEEL_FEEDBACK_LENGTH &&
           mecanum_e2e_check(id, s->data, s->length, 0u) &&
           mecanum_wheel_feedback_unpack(fb, s->data, s->length) == 0;
}

static uint32_t rejected(void)
{
    return board_stats(&board).rejected_frames;
}

/* ------------------------------------------------------------------------------------------ */
/* [States]                                                                                   */
/* ------------------------------------------------------------------------------------------ */

static void test_states_power_up_idle_sends_feedback_and_status_at_once(void)
{
    struct mecanum_wheel_status_t st;
    struct mecanum_wheel_feedback_t fb;

    begin("states: power-up in IDLE, feedback and status at once", 5u * MS);
    EXPECT(board_state(&board) == BOARD_IDLE);
    EXPECT(board_faults(&board) == 0u);
    EXPECT(fake.output_radps == 0.0 && fake.outputs >= 1u);
    EXPECT(fake.resets == 1u);
    board_step(&board, 5u * MS);
    EXPECT(fake.count == 2u);
    EXPECT(fake.sent[0].id == 0x042u && fake.sent[1].id == 0x032u); /* feedback, then status */
    EXPECT(last_status(&st) && st.state == MECANUM_WHEEL_STATUS_STATE_IDLE_CHOICE);
    EXPECT(last_feedback(&fb) && fb.armed == 0u && fb.faulted == 0u && fb.counter == 0u);
}

static void test_states_never_moves_without_arm(void)
{
    begin("states: a VELOCITY command without Arm moves nothing", 0u);
    command(10u * MS, 5000);
    board_step(&board, 50u * MS);
    EXPECT(board_state(&board) == BOARD_IDLE);
    EXPECT(board_target_radps(&board) == 0.0 && fake.output_radps == 0.0);
    EXPECT(board_stats(&board).accepted_commands == 1u); /* accepted: it counts */
}

static void test_states_disarm_ramps_at_the_stop_deceleration(void)
{
    begin("states: Disarm -> IDLE, ramp at the stop deceleration", 0u);
    arm_and_drive(10u * MS, 1000); /* 1 rad/s */
    EXPECT(board_state(&board) == BOARD_ARMED && fake.output_radps == 1.0);
    control(20u * MS, MECANUM_BOARD_CONTROL_ACTION_DISARM_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_IDLE);
    EXPECT(fake.output_radps == 1.0); /* the ramp starts at the next tick */
    board_step(&board, 21u * MS);
    EXPECT(fabs(fake.output_radps - 0.9) < 1e-12); /* 100 rad/s^2 * 1 ms */
    board_step(&board, 25u * MS);
    EXPECT(fabs(fake.output_radps - 0.5) < 1e-9);
    board_step(&board, 40u * MS);
    EXPECT(fake.output_radps == 0.0); /* 10 ticks of 0.1 rad/s */
}

/* ------------------------------------------------------------------------------------------ */
/* [Commands from the host]                                                                   */
/* ------------------------------------------------------------------------------------------ */

static void test_commands_arm_only_without_a_latched_fault(void)
{
    struct mecanum_wheel_status_t st;

    begin("commands: Arm IDLE -> ARMED, ignored with a latched fault", 0u);
    board_latch(&board, BOARD_FAULT_ENCODER);
    control(10u * MS, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_FAULT);
    board_step(&board, 100u * MS);
    EXPECT(last_status(&st) && st.fault_encoder == 1u && st.state == 2u);
    control(110u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    control(120u * MS, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_ARMED);
}

static void test_commands_arm_starts_the_watchdog(void)
{
    begin("commands: the watchdog starts at Arm", 0u);
    control(10u * MS, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, (int)NODE);
    board_step(&board, 109u * MS);
    EXPECT(board_state(&board) == BOARD_ARMED);
    board_step(&board, 110u * MS); /* no command within 100 ms of arming */
    EXPECT(board_state(&board) == BOARD_FAULT);
    EXPECT(board_faults(&board) == BOARD_FAULT_COMMAND_TIMEOUT);
}

static void test_commands_clear_faults_to_idle_and_persisting_cause_latches_again(void)
{
    begin("commands: ClearFaults -> IDLE (never ARMED), a persisting cause latches again", 0u);
    arm_and_drive(10u * MS, 1000);
    estop(20u * MS, false);
    board_latch(&board, BOARD_FAULT_UNDER_VOLTAGE);
    EXPECT(board_faults(&board) == (BOARD_FAULT_ESTOP | BOARD_FAULT_UNDER_VOLTAGE));
    control(30u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_IDLE && board_faults(&board) == 0u);
    fake.causes = BOARD_FAULT_ENCODER; /* still broken */
    board_latch(&board, BOARD_FAULT_ENCODER);
    control(40u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_FAULT && board_faults(&board) == BOARD_FAULT_ENCODER);
    fake.causes = 0u;
    control(50u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_IDLE && board_faults(&board) == 0u);
}

static void test_commands_addressing_target_node_and_all_boards(void)
{
    uint8_t data[3];

    begin("commands: BoardControl for another node is ignored, AllBoards acts", 0u);
    control(10u * MS, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, (int)OTHER_NODE);
    EXPECT(board_state(&board) == BOARD_IDLE);
    control(20u * MS, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, -1);
    EXPECT(board_state(&board) == BOARD_ARMED);
    /* The other node's frame still counted in the shared counter sequence: its counter
     * repeated on a frame for this board is rejected. */
    control_frame(MECANUM_BOARD_CONTROL_ACTION_DISARM_CHOICE, (int)NODE,
                  (uint8_t)(host_control_counter - 1u), data);
    deliver(30u * MS, MECANUM_BOARD_CONTROL_FRAME_ID, data, 3u);
    EXPECT(board_state(&board) == BOARD_ARMED && rejected() == 1u);
}

static void test_commands_actions_are_idempotent(void)
{
    begin("commands: Arm while ARMED, Disarm while IDLE/FAULT, ClearFaults with nothing", 0u);
    control(10u * MS, MECANUM_BOARD_CONTROL_ACTION_DISARM_CHOICE, (int)NODE);
    control(11u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_IDLE);
    arm_and_drive(20u * MS, 2000);
    control(30u * MS, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_ARMED && board_target_radps(&board) == 2.0);
    board_latch(&board, BOARD_FAULT_OVER_TEMPERATURE);
    control(40u * MS, MECANUM_BOARD_CONTROL_ACTION_DISARM_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_FAULT);
    EXPECT(rejected() == 0u);
}

static void test_commands_velocity_hold_and_the_board_maximum(void)
{
    struct mecanum_wheel_feedback_t fb;

    begin("commands: VELOCITY sets the target, HOLD zero and armed, clamp and Limited", 0u);
    arm_and_drive(10u * MS, -1500);
    EXPECT(board_target_radps(&board) == -1.5 && fake.output_radps == -1.5);
    command(20u * MS, 30000); /* beyond the board's 25 rad/s */
    EXPECT(board_target_radps(&board) == 25.0);
    board_step(&board, 30u * MS);
    EXPECT(last_feedback(&fb) && fb.limited == 1u && fb.armed == 1u);
    command(31u * MS, 25000); /* exactly the maximum: not limited */
    board_step(&board, 40u * MS);
    EXPECT(last_feedback(&fb) && fb.limited == 0u);
    {
        uint8_t data[4];

        command_frame(NODE, MECANUM_WHEEL_COMMAND_MODE_HOLD_CHOICE, 5000,
                      next_counter(&host_command_counter), data);
        deliver(41u * MS, 0x022u, data, 4u);
    }
    EXPECT(board_state(&board) == BOARD_ARMED && board_target_radps(&board) == 0.0);
}

/* ------------------------------------------------------------------------------------------ */
/* [Frame checks]                                                                             */
/* ------------------------------------------------------------------------------------------ */

static void test_frame_checks_crc_length_and_values(void)
{
    uint8_t data[4];
    uint8_t ctl[3];

    begin("frame checks: bad CRC, wrong length, undefined values are ignored and counted", 0u);
    arm_and_drive(10u * MS, 1000);
    command_frame(NODE, 1u, 3000, next_counter(&host_command_counter), data);
    data[0] ^= 0x01u;
    deliver(20u * MS, 0x022u, data, 4u);
    EXPECT(rejected() == 1u && board_target_radps(&board) == 1.0);
    command_frame(NODE, 1u, 3000, next_counter(&host_command_counter), data);
    deliver(21u * MS, 0x022u, data, 3u); /* one byte short */
    EXPECT(rejected() == 2u);
    command(22u * MS, 1000); /* the streak is broken */
    command_frame(NODE, 2u, 3000, next_counter(&host_command_counter), data); /* Mode 2 */
    deliver(23u * MS, 0x022u, data, 4u);
    command_frame(NODE, 1u, (int16_t)(-32767 - 1), next_counter(&host_command_counter), data);
    deliver(24u * MS, 0x022u, data, 4u); /* raw -32768 */
    EXPECT(rejected() == 4u && board_target_radps(&board) == 1.0);
    command(24u * MS + 500u, 1000); /* the streak is broken again */
    command_frame(OTHER_NODE, 1u, 3000, 1u, data); /* board 1's frame on board 2's id */
    deliver(25u * MS, 0x022u, data, 4u);
    EXPECT(rejected() == 5u);
    control_frame(0u, (int)NODE, next_counter(&host_control_counter), ctl); /* Action 0 */
    deliver(26u * MS, 0x010u, ctl, 3u);
    control_frame(4u, (int)NODE, next_counter(&host_control_counter), ctl); /* Action 4 */
    deliver(27u * MS, 0x010u, ctl, 3u);
    control_frame(MECANUM_BOARD_CONTROL_ACTION_DISARM_CHOICE, -1,
                  next_counter(&host_control_counter), ctl);
    ctl[2] = (uint8_t)(ctl[2] | 0x03u); /* AllBoards with TargetNode 3 */
    mecanum_e2e_protect(0x010u, ctl, 3u, 0u);
    deliver(28u * MS, 0x010u, ctl, 3u);
    EXPECT(rejected() == 8u && board_state(&board) == BOARD_ARMED);
    /* Reserved bits are ignored. */
    control_frame(MECANUM_BOARD_CONTROL_ACTION_DISARM_CHOICE, (int)NODE,
                  next_counter(&host_control_counter), ctl);
    ctl[2] = (uint8_t)(ctl[2] | 0xC0u);
    mecanum_e2e_protect(0x010u, ctl, 3u, 0u);
    deliver(29u * MS, 0x010u, ctl, 3u);
    EXPECT(board_state(&board) == BOARD_IDLE && rejected() == 8u);
}

static void test_frame_checks_alive_counter(void)
{
    uint8_t data[4];

    begin("frame checks: repeated ignored, skipped accepted, first after arm any counter", 0u);
    control(10u * MS, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, (int)NODE);
    command_frame(NODE, 1u, 1000, 9u, data); /* first after arming: any counter */
    deliver(11u * MS, 0x022u, data, 4u);
    EXPECT(board_target_radps(&board) == 1.0);
    command_frame(NODE, 1u, 2000, 9u, data); /* repeated */
    deliver(12u * MS, 0x022u, data, 4u);
    EXPECT(board_target_radps(&board) == 1.0 && rejected() == 1u);
    command_frame(NODE, 1u, 3000, 12u, data); /* skipped 10 and 11 */
    deliver(13u * MS, 0x022u, data, 4u);
    EXPECT(board_target_radps(&board) == 3.0);
    EXPECT(board_stats(&board).skipped_commands == 2u);
    command_frame(NODE, 1u, 4000, 13u, data); /* fresh */
    deliver(14u * MS, 0x022u, data, 4u);
    EXPECT(board_target_radps(&board) == 4.0 && board_stats(&board).accepted_commands == 3u);
    board_latch(&board, BOARD_FAULT_ENCODER);
    control(20u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    command_frame(NODE, 1u, 4000, 13u, data); /* first after ClearFaults: any counter */
    deliver(21u * MS, 0x022u, data, 4u);
    EXPECT(rejected() == 1u && board_stats(&board).accepted_commands == 4u);
}

static void test_frame_checks_three_rejected_in_a_row_latch(void)
{
    uint8_t data[4];
    int i;

    begin("frame checks: three rejected commands in a row latch BAD_COMMAND_FRAMES", 0u);
    arm_and_drive(10u * MS, 1000);
    command_frame(NODE, 1u, 1000, 0u, data);
    data[0] ^= 0x80u;
    for (i = 0; i < 2; i++) {
        deliver((uint32_t)(20 + i) * MS, 0x022u, data, 4u);
    }
    command(25u * MS, 1000); /* two, then a valid one: tolerated */
    EXPECT(board_state(&board) == BOARD_ARMED);
    for (i = 0; i < 2; i++) {
        deliver((uint32_t)(30 + i) * MS, 0x022u, data, 4u);
    }
    EXPECT(board_state(&board) == BOARD_ARMED);
    deliver(32u * MS, 0x022u, data, 4u);
    EXPECT(board_state(&board) == BOARD_FAULT);
    EXPECT(board_faults(&board) == BOARD_FAULT_BAD_COMMAND_FRAMES);
    EXPECT(fake.output_radps == 1.0); /* by the ramp, not at once */
    /* Bad BoardControl and EStop frames do not count towards the three. */
    begin("frame checks: bad BoardControl frames do not latch BAD_COMMAND_FRAMES", 0u);
    for (i = 0; i < 5; i++) {
        uint8_t ctl[3] = {0u, 0u, 0u};

        deliver((uint32_t)(10 + i) * MS, 0x010u, ctl, 3u);
    }
    EXPECT(rejected() == 5u && board_faults(&board) == 0u);
}

/* ------------------------------------------------------------------------------------------ */
/* [Command timeout]                                                                          */
/* ------------------------------------------------------------------------------------------ */

static void test_command_timeout_ramps_and_latches(void)
{
    begin("command timeout: no command for the timeout -> ramp, COMMAND_TIMEOUT, FAULT", 0u);
    arm_and_drive(10u * MS, 500);
    command(50u * MS, 500);
    board_step(&board, 149u * MS);
    EXPECT(board_state(&board) == BOARD_ARMED);
    board_step(&board, 150u * MS); /* 100 ms after the last valid command */
    EXPECT(board_state(&board) == BOARD_FAULT);
    EXPECT(board_faults(&board) == BOARD_FAULT_COMMAND_TIMEOUT);
    board_step(&board, 152u * MS);
    EXPECT(fabs(fake.output_radps - 0.3) < 1e-12);
    board_step(&board, 160u * MS);
    EXPECT(fake.output_radps == 0.0);
}

static void test_command_timeout_uses_receive_times_not_step_times(void)
{
    uint8_t data[4];

    begin("command timeout: frames count at their receive time, however late the step", 0u);
    arm_and_drive(10u * MS, 500);
    /* Commands every 10 ms, queued by the interrupt, the main loop 250 ms late. */
    command_frame(NODE, 1u, 600, next_counter(&host_command_counter), data);
    (void)board_rx_push(&board, 100u * MS, 0x022u, data, 4u);
    command_frame(NODE, 1u, 700, next_counter(&host_command_counter), data);
    (void)board_rx_push(&board, 190u * MS, 0x022u, data, 4u);
    board_step(&board, 260u * MS);
    EXPECT(board_state(&board) == BOARD_ARMED && board_target_radps(&board) == 0.7);
    board_step(&board, 290u * MS);
    EXPECT(board_state(&board) == BOARD_FAULT);
}

/* ------------------------------------------------------------------------------------------ */
/* [E-stop]                                                                                   */
/* ------------------------------------------------------------------------------------------ */

static void test_estop_stops_at_once_even_with_a_bad_crc(void)
{
    begin("e-stop: target zero at once, ESTOP, FAULT, even with a bad CRC (counted)", 0u);
    arm_and_drive(10u * MS, 5000);
    estop(20u * MS, true);
    EXPECT(board_state(&board) == BOARD_FAULT && board_faults(&board) == BOARD_FAULT_ESTOP);
    EXPECT(fake.output_radps == 0.0 && rejected() == 1u);
    control(30u * MS, MECANUM_BOARD_CONTROL_ACTION_ARM_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_FAULT); /* only ClearFaults releases it */
    command(31u * MS, 1000);
    EXPECT(board_target_radps(&board) == 0.0);
    control(40u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    EXPECT(board_state(&board) == BOARD_IDLE && board_faults(&board) == 0u);
}

static void test_estop_with_a_repeated_counter_still_stops(void)
{
    begin("e-stop: a repeated counter is counted and still stops", 0u);
    estop(10u * MS, false);
    control(20u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    arm_and_drive(30u * MS, 1000);
    host_estop_counter = 0u; /* the same counter as the first e-stop */
    estop(40u * MS, false);
    EXPECT(board_faults(&board) == BOARD_FAULT_ESTOP && rejected() == 1u);
}

static void test_estop_that_meets_a_full_queue_is_acted_on(void)
{
    uint8_t data[4];
    unsigned i;
    uint8_t stop[2] = {0u, 0u};

    begin("e-stop: an EStop lost to a full receive queue still latches", 0u);
    arm_and_drive(10u * MS, 1000);
    command_frame(NODE, 1u, 1000, 0u, data);
    for (i = 0u; i < BOARD_RX_QUEUE_LENGTH; i++) {
        EXPECT(board_rx_push(&board, 20u * MS, 0x022u, data, 4u));
    }
    EXPECT(!board_rx_push(&board, 20u * MS, MECANUM_E_STOP_FRAME_ID, stop, 2u));
    board_step(&board, 20u * MS);
    EXPECT(board_faults(&board) & BOARD_FAULT_ESTOP);
    EXPECT(board_stats(&board).rx_overflows == 1u);
}

/* ------------------------------------------------------------------------------------------ */
/* [Faults]                                                                                   */
/* ------------------------------------------------------------------------------------------ */

static void test_faults_immediate_or_ramped_stop_and_bits_in_every_status(void)
{
    struct mecanum_wheel_status_t st;

    begin("faults: OVER_CURRENT stops at once, OVER_TEMPERATURE by the ramp", 0u);
    arm_and_drive(10u * MS, 2000);
    board_latch(&board, BOARD_FAULT_OVER_CURRENT);
    EXPECT(fake.output_radps == 0.0 && board_state(&board) == BOARD_FAULT);
    begin("faults: the bits stay in every status until ClearFaults", 0u);
    arm_and_drive(10u * MS, 2000);
    board_latch(&board, BOARD_FAULT_OVER_TEMPERATURE);
    EXPECT(fake.output_radps == 2.0);
    board_step(&board, 12u * MS);
    EXPECT(fabs(fake.output_radps - 1.9) < 1e-12);
    board_step(&board, 300u * MS);
    EXPECT(last_status(&st) && st.fault_over_temperature == 1u && st.state == 2u);
    EXPECT(count_sent(0x032u) == 4u); /* 0, 100, 200, 300 ms */
    control(310u * MS, MECANUM_BOARD_CONTROL_ACTION_CLEAR_FAULTS_CHOICE, (int)NODE);
    board_step(&board, 400u * MS);
    EXPECT(last_status(&st) && st.fault_over_temperature == 0u && st.state == 0u);
}

/* ------------------------------------------------------------------------------------------ */
/* [Cyclic frames from the board]                                                             */
/* ------------------------------------------------------------------------------------------ */

static void test_cyclic_feedback_every_period_in_every_state(void)
{
    struct mecanum_wheel_feedback_t fb;

    begin("cyclic: WheelFeedback every period in every state, position wraps, speed saturates",
          0u);
    board_step(&board, 95u * MS);
    EXPECT(count_sent(0x042u) == 10u); /* 0, 10, ..., 90 ms */
    fake.counts = INT32_MAX;
    fake.velocity_radps = 40.0;
    board_step(&board, 100u * MS);
    /* INT32_MAX = 0x7FFFFFFF: its low 19 bits 0x7FFFF are -1 as a signed 19-bit field */
    EXPECT(last_feedback(&fb) && fb.position == -1 && fb.velocity == 32767);
    EXPECT(fb.counter == 10u);
    fake.counts = INT32_MIN;
    fake.velocity_radps = -0.0025; /* a tie: -3 mrad/s */
    board_latch(&board, BOARD_FAULT_ENCODER);
    board_step(&board, 110u * MS);
    /* INT32_MIN = 0x80000000: its low 19 bits are 0 */
    EXPECT(last_feedback(&fb) && fb.position == 0 && fb.velocity == -3);
    EXPECT(fb.faulted == 1u && fb.armed == 0u);
    fake.velocity_radps = NAN;
    board_step(&board, 120u * MS);
    EXPECT(last_feedback(&fb) && fb.velocity == 0);
    board_step(&board, 180u * MS);
    EXPECT(last_feedback(&fb) && fb.counter == 2u); /* 18 frames: the counter wrapped */
}

static void test_cyclic_position_wraps_to_the_signed_19_bit_field(void)
{
    begin("cyclic: Position is the count modulo 2^19, signed, as the DBC declares it", 0u);
    EXPECT(board_wrap_position(0) == 0 && board_wrap_position(-1) == -1);
    EXPECT(board_wrap_position(262143) == 262143);   /* 2^18 - 1: the largest */
    EXPECT(board_wrap_position(262144) == -262144);  /* 2^18 wraps to the smallest */
    EXPECT(board_wrap_position(-262145) == 262143);
    EXPECT(board_wrap_position(INT32_MAX) == -1 && board_wrap_position(INT32_MIN) == 0);
    EXPECT(mecanum_wheel_feedback_position_is_in_range(board_wrap_position(262144)));
    EXPECT(!mecanum_wheel_feedback_position_is_in_range(262144));
}

static void test_cyclic_sample_time_counts_50_us_ticks_from_boot_and_wraps(void)
{
    struct mecanum_wheel_feedback_t fb;
    uint32_t start = 0xFFFFFFFFu - 25u * MS; /* the microsecond clock wraps 25 ms after boot */

    begin("cyclic: SampleTime in 50 us from boot, wrapping at 409.6 ms, Restarted until then",
          start);
    /* the constants are the DBC's: one tick is SampleTime's scale, the wrap its raw range */
    EXPECT(fabs(mecanum_wheel_feedback_sample_time_decode(1u) - 50e-6) < 1e-15);
    EXPECT(MECANUM_WHEEL_FEEDBACK_SAMPLE_TIME_RAW_MAX + 1u == BOARD_SAMPLE_TIME_WRAP);
    board_step(&board, start);
    EXPECT(last_feedback(&fb) && fb.sample_time == 0u && fb.restarted == 1u);
    board_step(&board, start + 30u * MS); /* across the microsecond wrap: 600 ticks */
    EXPECT(last_feedback(&fb) && fb.sample_time == 600u && fb.restarted == 1u);
    board_step(&board, start + 400u * MS);
    EXPECT(last_feedback(&fb) && fb.sample_time == 8000u && fb.restarted == 1u);
    board_step(&board, start + 410u * MS); /* 8200 ticks: wrapped, no longer restarted */
    EXPECT(last_feedback(&fb) && fb.sample_time == 8u && fb.restarted == 0u);
    board_step(&board, start + 4990u * MS);
    fake.count = 0u; /* the fake's log holds 512 frames: keep only what comes next */
    board_step(&board, start + 5000u * MS); /* 100000 ticks = 12 wraps + 1696 */
    EXPECT(last_feedback(&fb) && fb.sample_time == 1696u && fb.restarted == 0u);
    board_boot(&board, start + 5003u * MS); /* a reset: the clock restarts, Restarted again */
    board_step(&board, start + 5003u * MS);
    EXPECT(last_feedback(&fb) && fb.sample_time == 0u && fb.restarted == 1u);
    board_step(&board, start + 5013u * MS);
    EXPECT(last_feedback(&fb) && fb.sample_time == 200u && fb.restarted == 1u);
}

static void test_cyclic_status_readings_version_and_rejected_modulo_256(void)
{
    struct mecanum_wheel_status_t st;
    uint8_t bad[3] = {0u, 0u, 0u};
    unsigned i;

    begin("cyclic: WheelStatus readings saturate and round, version, rejected modulo 256", 0u);
    fake.readings.bus_voltage_v = 24.125;  /* tie: 97 */
    fake.readings.motor_current_a = 40.0;  /* saturates: 31.75 A */
    fake.readings.temperature_c = -300.0;  /* saturates: -40 degC */
    for (i = 0u; i < 258u; i++) {
        deliver(1u + i * 100u, 0x010u, bad, 3u);
    }
    board_step(&board, 100u * MS);
    EXPECT(last_status(&st));
    EXPECT(st.bus_voltage == 97u && st.motor_current == 127 && st.temperature == 0u);
    EXPECT(st.firmware_major == MECANUM_PROTOCOL_VERSION && st.firmware_minor == 7u);
    EXPECT(st.rejected_frames == 2u && st.counter == 1u);
    fake.readings.motor_current_a = -3.125; /* tie: -13 */
    fake.readings.temperature_c = 20.5;     /* tie: 61 */
    board_step(&board, 200u * MS);
    EXPECT(last_status(&st) && st.motor_current == -13 && st.temperature == 61u);
}

static void test_cyclic_schedule_is_absolute_and_survives_clock_wrap(void)
{
    uint32_t start = 0xFFFFFFFFu - 25u * MS; /* the clock wraps 25 ms after boot */
    uint32_t k;

    begin("cyclic: absolute schedule across a late main loop and the clock's wrap", start);
    for (k = 0u; k < 143u; k++) {
        board_step(&board, start + k * 7u * MS); /* steps of 7 ms: every slot still fires */
    }
    board_step(&board, start + 1000u * MS);
    EXPECT(count_sent(0x042u) == 101u);
    EXPECT(count_sent(0x032u) == 11u);
    arm_and_drive(start + 1010u * MS, 1000);
    board_step(&board, start + 1110u * MS);
    EXPECT(board_state(&board) == BOARD_ARMED);
    board_step(&board, start + 1111u * MS);
    EXPECT(board_state(&board) == BOARD_FAULT); /* the watchdog across the wrap */
}

static void test_cyclic_a_full_mailbox_drops_and_counts(void)
{
    begin("cyclic: a frame the CAN peripheral refuses is dropped and counted, never waited for",
          0u);
    fake.mailbox_full = true;
    board_step(&board, 20u * MS);
    EXPECT(board_stats(&board).tx_dropped == 4u && board_stats(&board).feedback_sent == 3u);
}

/* ------------------------------------------------------------------------------------------ */
/* [Reboot], [Frame checks] acceptance filters, configuration                                 */
/* ------------------------------------------------------------------------------------------ */

static void test_reboot_restarts_idle_with_counters_and_encoder_at_zero(void)
{
    struct mecanum_wheel_feedback_t fb;

    begin("reboot: IDLE, alive counters 0, encoder 0, latches cleared", 0u);
    arm_and_drive(10u * MS, 1000);
    board_latch(&board, BOARD_FAULT_OVER_TEMPERATURE);
    fake.counts = 12345;
    board_step(&board, 50u * MS);
    board_boot(&board, 60u * MS);
    EXPECT(board_state(&board) == BOARD_IDLE && board_faults(&board) == 0u);
    EXPECT(fake.output_radps == 0.0 && fake.resets == 2u);
    board_step(&board, 60u * MS);
    EXPECT(last_feedback(&fb) && fb.counter == 0u && fb.position == 0);
    EXPECT(board_stats(&board).feedback_sent == 1u);
}

static void test_acceptance_filters_keep_only_the_boards_ids(void)
{
    uint32_t ids[BOARD_FILTER_COUNT];
    uint8_t data[4];

    begin("filters: EStop, BoardControl and the board's own WheelCommand only", 0u);
    board_filter_ids(NODE, ids);
    EXPECT(ids[0] == 0x000u && ids[1] == 0x010u && ids[2] == 0x022u);
    command_frame(OTHER_NODE, 1u, 1000, 0u, data);
    EXPECT(!board_rx_push(&board, 10u * MS, 0x021u, data, 4u));
    EXPECT(!board_rx_push(&board, 10u * MS, 0x032u, data, 4u));
    board_step(&board, 10u * MS);
    EXPECT(rejected() == 0u && board_stats(&board).accepted_commands == 0u);
}

static void test_configuration_is_checked(void)
{
    board_hal_t hal = fake_hal();
    board_config_t config = CONFIG;

    cases++;
    current_case = "configuration: a bad value is refused, naming it";
    EXPECT(board_init(&board, 16u, &config, &hal) == BOARD_CONFIG_BAD_NODE_ID);
    config.feedback_period_us = 0u;
    EXPECT(board_init(&board, NODE, &config, &hal) == BOARD_CONFIG_BAD_PERIOD);
    config = CONFIG;
    config.command_timeout_us = 0u;
    EXPECT(board_init(&board, NODE, &config, &hal) == BOARD_CONFIG_BAD_TIMEOUT);
    config = CONFIG;
    config.stop_deceleration_radps2 = NAN;
    EXPECT(board_init(&board, NODE, &config, &hal) == BOARD_CONFIG_BAD_DECELERATION);
    config = CONFIG;
    config.max_speed_radps = -1.0;
    EXPECT(board_init(&board, NODE, &config, &hal) == BOARD_CONFIG_BAD_MAX_SPEED);
    config = CONFIG;
    config.firmware_minor = 16u;
    EXPECT(board_init(&board, NODE, &config, &hal) == BOARD_CONFIG_BAD_VERSION);
    config = CONFIG;
    hal.read_sensors = NULL;
    EXPECT(board_init(&board, NODE, &config, &hal) == BOARD_CONFIG_BAD_HAL);
}

int main(void)
{
    test_states_power_up_idle_sends_feedback_and_status_at_once();
    test_states_never_moves_without_arm();
    test_states_disarm_ramps_at_the_stop_deceleration();
    test_commands_arm_only_without_a_latched_fault();
    test_commands_arm_starts_the_watchdog();
    test_commands_clear_faults_to_idle_and_persisting_cause_latches_again();
    test_commands_addressing_target_node_and_all_boards();
    test_commands_actions_are_idempotent();
    test_commands_velocity_hold_and_the_board_maximum();
    test_frame_checks_crc_length_and_values();
    test_frame_checks_alive_counter();
    test_frame_checks_three_rejected_in_a_row_latch();
    test_command_timeout_ramps_and_latches();
    test_command_timeout_uses_receive_times_not_step_times();
    test_estop_stops_at_once_even_with_a_bad_crc();
    test_estop_with_a_repeated_counter_still_stops();
    test_estop_that_meets_a_full_queue_is_acted_on();
    test_faults_immediate_or_ramped_stop_and_bits_in_every_status();
    test_cyclic_feedback_every_period_in_every_state();
    test_cyclic_position_wraps_to_the_signed_19_bit_field();
    test_cyclic_sample_time_counts_50_us_ticks_from_boot_and_wraps();
    test_cyclic_status_readings_version_and_rejected_modulo_256();
    test_cyclic_schedule_is_absolute_and_survives_clock_wrap();
    test_cyclic_a_full_mailbox_drops_and_counts();
    test_reboot_restarts_idle_with_counters_and_encoder_at_zero();
    test_acceptance_filters_keep_only_the_boards_ids();
    test_configuration_is_checked();
    printf("test_board: %d cases, %d checks, %d failures\n", cases, checks, failures);
    return failures == 0 ? 0 : 1;
}
