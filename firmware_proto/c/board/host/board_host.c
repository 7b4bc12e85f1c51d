/*
 * board_host: four C wheel boards (board.c) on a SocketCAN interface, with the Python
 * simulator's motor and encoder model (motor.c), ground truth and a subset of its fault
 * injection: what `mecanum-drive sim` does, with the C firmware in place of
 * mecanum_drive/sim/firmware.py (docs/firmware.md, "The host build").  Linux only.
 *
 *   board_host --channel vcan0
 *       --wheel NAME,NODE_ID,DIRECTION,COUNTS_PER_WHEEL_RAD      (four times, in wheel order)
 *       --forward T11,...,T34          the least-squares forward kinematics T+ (3 x 4, by row):
 *                                      (vx, vy, wz) = T+ (ground speeds, wheel sign)
 *       --firmware FEEDBACK_S,STATUS_S,COMMAND_TIMEOUT_S,STOP_DECELERATION_RADPS2
 *       --motor TAU_S,MAX_ACCEL_RADPS2,MAX_SPEED_RADPS,VELOCITY_NOISE_RADPS
 *       [--truth-log FILE] [--truth-rate HZ] [--control SOCKET] [--duration S] [--seed N]
 *       [--latch WHEEL,FLAG,AT_S[,DURATION_S]]...
 *
 * tests/hil/drive_rig.py derives every value from the robot configuration (YAML is parsed on
 * the Python side only).  The main loop steps the boards on a 1 ms grid from the start (the
 * speed loop's period), each received frame at its kernel receive time; the motors and the
 * ground truth are integrated between those instants, in closed form.
 *
 * Output as `mecanum-drive sim` writes it: --truth-log lines (docs/sim.md), a progress line
 * on stderr every 5 s ("t=... s: N frames sent, ..."), and the control socket's replies for
 * ping, truth, faults, and inject with fault silence or latch_fault (the others are refused:
 * the C boards have no link or reboot model here).
 *
 * --channel - runs without a bus (frames sent are counted and dropped, none is received): for
 * the host tests of the truth log and the control socket where the kernel has no CAN.
 *
 * Exit status: 0 after --duration, SIGTERM or SIGHUP; 130 after SIGINT; 1 when the bus or a
 * socket cannot be opened; 2 for bad arguments.
 */

#define _GNU_SOURCE /* ppoll, accept4 */

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <net/if.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>

#include "board.h"
#include "mecanum.h"
#include "mecanum_protocol.h"
#include "motor.h"

#define WHEELS (4)
#define GRID_US (1000u)
#define MAX_EVENTS (64)
#define MAX_LOG (200)
#define MAX_CLIENTS (8)
#define PROGRESS_EVERY_US (5000000u)
#define REQUEST_MAX (4096)
#define REPLY_MAX (65536)
/* What a sensor reads while a fault's cause persists (sim/hardware.py). */
#define OVER_CURRENT_READING_A (40.0)
#define OVER_TEMPERATURE_READING_C (95.0)
#define UNDER_VOLTAGE_READING_V (18.0)

static const char *const FAULT_NAMES[7] = {
    "OVER_CURRENT",  "OVER_TEMPERATURE",   "ENCODER_FAULT", "COMMAND_TIMEOUT",
    "UNDER_VOLTAGE", "BAD_COMMAND_FRAMES", "ESTOP"};
static const char *const STATE_NAMES[3] = {"IDLE", "ARMED", "FAULT"};

typedef struct {
    char name[32];
    uint8_t node_id;
    double direction;
    motor_t motor;
    board_t board;
    double target_radps;
    int cause_count[7];
    int silence_feedback;
    int silence_status;
} wheel_t;

typedef enum { EVENT_START, EVENT_END } event_kind_t;
typedef enum { FAULT_SILENCE, FAULT_LATCH } fault_kind_t;

typedef struct {
    uint64_t at_us;
    event_kind_t kind;
    fault_kind_t fault;
    int wheel;      /* index, or -1: all */
    int frames;     /* silence: 1 feedback, 2 status, 3 all */
    int flag;       /* latch: bit index */
    double duration_s; /* < 0: none */
    bool used;
} event_t;

typedef struct {
    double t_s;
    bool end;
    int wheel;
    char what[96];
} log_entry_t;

static wheel_t wheels[WHEELS];
static double forward[3][4];
static board_config_t firmware;
static motor_params_t motor_params;
static int can_fd = -1;
static uint64_t start_us;
static uint64_t world_us;
static double pose_x, pose_y, pose_theta, distance_m;
static event_t events[MAX_EVENTS];
static log_entry_t fault_log[MAX_LOG];
static int log_count;
static unsigned long frames_sent, frames_received, send_errors;
static volatile sig_atomic_t stop_signal;

/* ------------------------------------------------------------------------------------------ */
/* Small helpers                                                                              */
/* ------------------------------------------------------------------------------------------ */

static void die(int status, const char *format, ...)
{
    va_list args;

    va_start(args, format);
    fputs("board_host: ", stderr);
    vfprintf(stderr, format, args);
    fputc('\n', stderr);
    va_end(args);
    exit(status);
}

static uint64_t clock_us(clockid_t clock)
{
    struct timespec ts;

    clock_gettime(clock, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static uint64_t mono_us(void)
{
    return clock_us(CLOCK_MONOTONIC);
}

static double elapsed_s(uint64_t t_us)
{
    return (double)(t_us - start_us) / 1e6;
}

static int wheel_index(const char *name)
{
    int i;

    for (i = 0; i < WHEELS; i++) {
        if (strcmp(wheels[i].name, name) == 0) {
            return i;
        }
    }
    return strcmp(name, "all") == 0 ? -1 : -2;
}

static int flag_index(const char *name)
{
    int i;
    char upper[32];
    size_t k;

    for (k = 0u; k + 1u < sizeof(upper) && name[k] != '\0'; k++) {
        upper[k] = (char)(name[k] >= 'a' && name[k] <= 'z' ? name[k] - 'a' + 'A' : name[k]);
    }
    upper[k] = '\0';
    for (i = 0; i < 7; i++) {
        if (strcmp(FAULT_NAMES[i], upper) == 0) {
            return i;
        }
    }
    return -1;
}

/* ------------------------------------------------------------------------------------------ */
/* The HAL of one wheel                                                                       */
/* ------------------------------------------------------------------------------------------ */

static bool hal_send(void *context, uint32_t id, const uint8_t *data, uint8_t length)
{
    wheel_t *w = (wheel_t *)context;
    struct can_frame frame;
    uint32_t base = id & 0x7F0u;

    /* A silenced link drops the frame; the board does not know (sim/link.py). */
    if ((base == MECANUM_WHEEL_FEEDBACK_FRAME_ID && w->silence_feedback > 0) ||
        (base == MECANUM_WHEEL_STATUS_FRAME_ID && w->silence_status > 0)) {
        return true;
    }
    if (can_fd < 0) { /* --channel -: no bus */
        frames_sent++;
        return true;
    }
    memset(&frame, 0, sizeof(frame));
    frame.can_id = id;
    frame.len = length;
    memcpy(frame.data, data, length);
    if (write(can_fd, &frame, sizeof(frame)) != (ssize_t)sizeof(frame)) {
        send_errors++;
        return false;
    }
    frames_sent++;
    return true;
}

static void hal_motor(void *context, double target_radps)
{
    ((wheel_t *)context)->target_radps = target_radps;
}

static int32_t hal_counts(void *context)
{
    return (int32_t)(uint32_t)(uint64_t)motor_encoder_counts(&((wheel_t *)context)->motor);
}

static double hal_velocity(void *context)
{
    return motor_measured_velocity_radps(&((wheel_t *)context)->motor);
}

static void hal_reset(void *context)
{
    motor_reset_encoder(&((wheel_t *)context)->motor);
}

static uint8_t hal_causes(void *context)
{
    const wheel_t *w = (const wheel_t *)context;
    uint8_t bits = 0u;
    int i;

    for (i = 0; i < 7; i++) {
        if (w->cause_count[i] > 0) {
            bits = (uint8_t)(bits | (1u << i));
        }
    }
    return bits;
}

static void hal_sensors(void *context, board_readings_t *readings)
{
    wheel_t *w = (wheel_t *)context;
    uint8_t causes = hal_causes(context);

    readings->bus_voltage_v = (causes & BOARD_FAULT_UNDER_VOLTAGE) ? UNDER_VOLTAGE_READING_V : 24.0;
    readings->motor_current_a =
        (causes & BOARD_FAULT_OVER_CURRENT) ? OVER_CURRENT_READING_A : motor_current_a(&w->motor);
    readings->temperature_c =
        (causes & BOARD_FAULT_OVER_TEMPERATURE) ? OVER_TEMPERATURE_READING_C : 35.0;
}

/* ------------------------------------------------------------------------------------------ */
/* Faults: the timeline and the log                                                           */
/* ------------------------------------------------------------------------------------------ */

static void describe(const event_t *e, char *out, size_t size)
{
    char duration[40] = "";

    if (e->fault == FAULT_SILENCE) {
        const char *frames = e->frames == 1 ? "feedback" : e->frames == 2 ? "status" : "all";

        if (e->duration_s >= 0.0) {
            snprintf(duration, sizeof(duration), " for %g s", e->duration_s);
        }
        snprintf(out, size, "silence %s frames%s", frames, duration);
    } else {
        char flag[32];
        size_t k;

        for (k = 0u; FAULT_NAMES[e->flag][k] != '\0' && k + 1u < sizeof(flag); k++) {
            char c = FAULT_NAMES[e->flag][k];

            flag[k] = (char)(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c);
        }
        flag[k] = '\0';
        if (e->duration_s >= 0.0) {
            snprintf(duration, sizeof(duration), ", cause persists %g s", e->duration_s);
        }
        snprintf(out, size, "latch %s%s", flag, duration);
    }
}

static void record(uint64_t t_us, const event_t *e, int wheel)
{
    log_entry_t *entry;

    if (log_count == MAX_LOG) {
        memmove(&fault_log[0], &fault_log[1], sizeof(fault_log[0]) * (MAX_LOG - 1));
        log_count--;
    }
    entry = &fault_log[log_count++];
    entry->t_s = elapsed_s(t_us);
    entry->end = e->kind == EVENT_END;
    entry->wheel = wheel;
    describe(e, entry->what, sizeof(entry->what));
    fprintf(stderr, "board_host: sim fault: t=%.4f s %s: %s%s\n", entry->t_s, wheels[wheel].name,
            entry->end ? "end of: " : "", entry->what);
}

static bool schedule(const event_t *e)
{
    int i;

    for (i = 0; i < MAX_EVENTS; i++) {
        if (!events[i].used) {
            events[i] = *e;
            events[i].used = true;
            return true;
        }
    }
    return false;
}

/* Apply one event to one wheel (its start schedules its end). */
static void apply(uint64_t t_us, event_t *e, int i)
{
    wheel_t *w = &wheels[i];
    int delta = e->kind == EVENT_START ? 1 : -1;

    record(t_us, e, i);
    if (e->fault == FAULT_SILENCE) {
        if (e->frames & 1) {
            w->silence_feedback += delta;
        }
        if (e->frames & 2) {
            w->silence_status += delta;
        }
    } else if (e->kind == EVENT_START) {
        if (e->duration_s >= 0.0) {
            w->cause_count[e->flag]++;
        }
        board_latch(&w->board, (uint8_t)(1u << e->flag));
    } else {
        w->cause_count[e->flag]--;
    }
    if (e->kind == EVENT_START && e->duration_s >= 0.0) {
        event_t end = *e;

        end.kind = EVENT_END;
        end.wheel = i;
        end.at_us = t_us + (uint64_t)llround(e->duration_s * 1e6);
        (void)schedule(&end);
    }
}

static void run_events(uint64_t t_us)
{
    bool again = true;

    while (again) {
        int i;
        int soonest = -1;

        for (i = 0; i < MAX_EVENTS; i++) {
            if (events[i].used && events[i].at_us <= t_us &&
                (soonest < 0 || events[i].at_us < events[soonest].at_us)) {
                soonest = i;
            }
        }
        again = soonest >= 0;
        if (again) {
            event_t e = events[soonest];

            events[soonest].used = false;
            if (e.wheel < 0) {
                for (i = 0; i < WHEELS; i++) {
                    apply(t_us, &e, i);
                }
            } else {
                apply(t_us, &e, e.wheel);
            }
        }
    }
}

/* ------------------------------------------------------------------------------------------ */
/* The world: motors, ground truth, the boards' 1 ms grid                                     */
/* ------------------------------------------------------------------------------------------ */

/* se2.integrate: the pose moves on the arc of a constant body twist. */
static void integrate_pose(double vx, double vy, double wz, double dt_s)
{
    double dtheta = wz * dt_s;
    double s_over;
    double c_over;
    double dx;
    double dy;
    double c = cos(pose_theta);
    double s = sin(pose_theta);

    if (fabs(dtheta) < 1e-6) {
        s_over = 1.0 - dtheta * dtheta / 6.0;
        c_over = dtheta / 2.0 - dtheta * dtheta * dtheta / 24.0;
    } else {
        s_over = sin(dtheta) / dtheta;
        c_over = (1.0 - cos(dtheta)) / dtheta;
    }
    dx = (vx * s_over - vy * c_over) * dt_s;
    dy = (vx * c_over + vy * s_over) * dt_s;
    pose_x += c * dx - s * dy;
    pose_y += s * dx + c * dy;
    pose_theta = remainder(pose_theta + dtheta, 2.0 * M_PI);
    if (pose_theta == -M_PI) {
        pose_theta = M_PI;
    }
}

static void twist_of(const double ground[WHEELS], double *vx, double *vy, double *wz)
{
    double out[3];
    int r;

    for (r = 0; r < 3; r++) {
        out[r] = forward[r][0] * ground[0] + forward[r][1] * ground[1] +
                 forward[r][2] * ground[2] + forward[r][3] * ground[3];
    }
    *vx = out[0];
    *vy = out[1];
    *wz = out[2];
}

static void step_boards(uint64_t t_us)
{
    int i;

    for (i = 0; i < WHEELS; i++) {
        board_step(&wheels[i].board, (uint32_t)t_us);
    }
}

/* Integrate to t_us, stepping the boards at every grid point on the way. */
static void advance_world(uint64_t t_us)
{
    while (world_us < t_us) {
        uint64_t grid = start_us + ((world_us - start_us) / GRID_US + 1u) * GRID_US;
        uint64_t next = grid < t_us ? grid : t_us;
        double dt = (double)(next - world_us) / 1e6;
        double ground[WHEELS];
        double vx;
        double vy;
        double wz;
        int i;

        for (i = 0; i < WHEELS; i++) {
            ground[i] = motor_step(&wheels[i].motor, wheels[i].target_radps, dt) *
                        wheels[i].direction / dt;
        }
        twist_of(ground, &vx, &vy, &wz);
        integrate_pose(vx, vy, wz, dt);
        distance_m += hypot(vx, vy) * dt;
        world_us = next;
        run_events(next);
        if (next == grid) {
            step_boards(next);
        }
    }
}

/* ------------------------------------------------------------------------------------------ */
/* JSON out: the truth line, replies                                                          */
/* ------------------------------------------------------------------------------------------ */

typedef struct {
    char *data;
    size_t size;
    size_t used;
} text_t;

static void put(text_t *t, const char *format, ...)
{
    va_list args;
    int n;

    if (t->used >= t->size) {
        return;
    }
    va_start(args, format);
    n = vsnprintf(t->data + t->used, t->size - t->used, format, args);
    va_end(args);
    if (n > 0) {
        t->used += (size_t)n;
        if (t->used > t->size) {
            t->used = t->size;
        }
    }
}

static void put_number(text_t *t, double value)
{
    if (isfinite(value)) {
        put(t, "%.17g", value);
    } else {
        put(t, "null");
    }
}

static void put_truth(text_t *t)
{
    double ground[WHEELS];
    double vx;
    double vy;
    double wz;
    double now_s = (double)world_us / 1e6;
    int i;
    int f;

    for (i = 0; i < WHEELS; i++) {
        ground[i] = wheels[i].direction * wheels[i].motor.velocity_radps;
    }
    twist_of(ground, &vx, &vy, &wz);
    put(t, "{\"t\":");
    put_number(t, now_s);
    put(t, ",\"pose\":{\"x\":");
    put_number(t, pose_x);
    put(t, ",\"y\":");
    put_number(t, pose_y);
    put(t, ",\"theta\":");
    put_number(t, pose_theta);
    put(t, "},\"twist\":{\"vx\":");
    put_number(t, vx);
    put(t, ",\"vy\":");
    put_number(t, vy);
    put(t, ",\"wz\":");
    put_number(t, wz);
    put(t, "},\"distance_m\":");
    put_number(t, distance_m);
    put(t, ",\"wheels\":{");
    for (i = 0; i < WHEELS; i++) {
        const wheel_t *w = &wheels[i];
        uint8_t faults = board_faults(&w->board);
        bool first = true;

        put(t, "%s\"%s\":{\"node_id\":%u,\"state\":\"%s\",\"faults\":[", i ? "," : "", w->name,
            (unsigned)w->node_id, STATE_NAMES[board_state(&w->board)]);
        for (f = 0; f < 7; f++) {
            if (faults & (1u << f)) {
                put(t, "%s\"%s\"", first ? "" : ",", FAULT_NAMES[f]);
                first = false;
            }
        }
        put(t, "],\"speed_radps\":");
        put_number(t, ground[i]);
        put(t, ",\"ground_speed_radps\":");
        put_number(t, ground[i]);
        put(t, ",\"target_radps\":");
        put_number(t, w->direction * board_target_radps(&w->board));
        put(t, ",\"angle_rad\":");
        put_number(t, w->direction * w->motor.angle_rad);
        put(t, ",\"encoder_counts\":%ld,\"ground_fraction\":1.0,\"encoder_frozen\":false,"
               "\"down\":false}",
            (long)(int32_t)(uint32_t)(uint64_t)motor_encoder_counts(&w->motor));
    }
    put(t, "},\"elapsed_s\":");
    put_number(t, elapsed_s(world_us));
    put(t, "}");
}

/* ------------------------------------------------------------------------------------------ */
/* The control socket (a subset of mecanum_drive/sim/control.py)                              */
/* ------------------------------------------------------------------------------------------ */

/* The value of "key" in a flat JSON object: a string into out, or a number into *number.
 * Returns 's' (string), 'n' (number), 'z' (null), 0 (absent or something else). */
static char json_value(const char *json, const char *key, char *out, size_t size,
                       double *number)
{
    char pattern[64];
    const char *p;

    snprintf(pattern, sizeof(pattern), "\"%s\"", key);
    p = strstr(json, pattern);
    if (p == NULL) {
        return 0;
    }
    p += strlen(pattern);
    while (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r') {
        p++;
    }
    if (*p != ':') {
        return 0;
    }
    p++;
    while (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r') {
        p++;
    }
    if (*p == '"') {
        size_t k = 0u;

        p++;
        while (*p != '"' && *p != '\0' && k + 1u < size) {
            out[k++] = *p++;
        }
        out[k] = '\0';
        return *p == '"' ? 's' : 0;
    }
    if (strncmp(p, "null", 4u) == 0) {
        return 'z';
    }
    {
        char *end;
        double value = strtod(p, &end);

        if (end == p) {
            return 0;
        }
        *number = value;
        return 'n';
    }
}

static void reply_error(text_t *t, const char *code, const char *key, const char *message)
{
    put(t, "{\"ok\":false,\"error\":{\"code\":\"%s\",\"message\":\"%s: %s\",\"issues\":"
           "[{\"key\":\"%s\",\"message\":\"%s\"}]}}",
        code, key, message, key, message);
}

static void handle_inject(const char *request, text_t *t)
{
    char fault[32] = "";
    char wheel[32] = "";
    char text[32] = "";
    double number = 0.0;
    event_t e;
    char kind;
    uint64_t now = world_us;

    memset(&e, 0, sizeof(e));
    e.duration_s = -1.0;
    if (json_value(request, "fault", fault, sizeof(fault), &number) != 's') {
        reply_error(t, "bad_request", "fault", "missing (silence or latch_fault)");
        return;
    }
    if (json_value(request, "wheel", wheel, sizeof(wheel), &number) != 's' ||
        (e.wheel = wheel_index(wheel)) < -1) {
        reply_error(t, "bad_request", "wheel", "expected a wheel name or all");
        return;
    }
    kind = json_value(request, "duration_s", text, sizeof(text), &number);
    if (kind == 'n') {
        if (!(number > 0.0)) {
            reply_error(t, "bad_request", "duration_s", "expected a number > 0 or null");
            return;
        }
        e.duration_s = number;
    }
    if (json_value(request, "after_s", text, sizeof(text), &number) == 'n') {
        if (!(number >= 0.0)) {
            reply_error(t, "bad_request", "after_s", "expected a number >= 0");
            return;
        }
        now += (uint64_t)llround(number * 1e6);
    }
    if (strcmp(fault, "silence") == 0) {
        e.fault = FAULT_SILENCE;
        e.frames = 3;
        if (json_value(request, "frames", text, sizeof(text), &number) == 's') {
            e.frames = strcmp(text, "feedback") == 0 ? 1
                       : strcmp(text, "status") == 0 ? 2
                       : strcmp(text, "all") == 0    ? 3
                                                     : 0;
        }
        if (e.frames == 0) {
            reply_error(t, "bad_request", "frames", "expected feedback, status or all");
            return;
        }
    } else if (strcmp(fault, "latch_fault") == 0) {
        e.fault = FAULT_LATCH;
        if (json_value(request, "flag", text, sizeof(text), &number) != 's' ||
            (e.flag = flag_index(text)) < 0) {
            reply_error(t, "bad_request", "flag", "expected a fault name (over_current, ...)");
            return;
        }
    } else {
        reply_error(t, "bad_request", "fault",
                    "the C host build injects silence and latch_fault only");
        return;
    }
    e.kind = EVENT_START;
    e.at_us = now;
    if (!schedule(&e)) {
        reply_error(t, "busy", "fault", "too many pending faults");
        return;
    }
    {
        char what[96];
        int i;
        bool first = true;

        describe(&e, what, sizeof(what));
        put(t, "{\"ok\":true,\"op\":\"inject\",\"injected\":[");
        for (i = 0; i < WHEELS; i++) {
            if (e.wheel == -1 || e.wheel == i) {
                put(t, "%s{\"wheel\":\"%s\",\"fault\":\"%s\",\"at_s\":", first ? "" : ",",
                    wheels[i].name, what);
                put_number(t, elapsed_s(now));
                put(t, "}");
                first = false;
            }
        }
        put(t, "]}");
    }
    run_events(world_us); /* applied at once when due now */
}

static void handle_request(const char *request, text_t *t)
{
    char op[16] = "";
    double number = 0.0;
    int i;

    if (json_value(request, "op", op, sizeof(op), &number) != 's') {
        reply_error(t, "bad_request", "op", "expected one of inject, truth, faults, ping");
    } else if (strcmp(op, "ping") == 0) {
        put(t, "{\"ok\":true,\"op\":\"ping\"}");
    } else if (strcmp(op, "truth") == 0) {
        put(t, "{\"ok\":true,\"op\":\"truth\",\"truth\":");
        put_truth(t);
        put(t, "}");
    } else if (strcmp(op, "faults") == 0) {
        put(t, "{\"ok\":true,\"op\":\"faults\",\"faults\":[");
        for (i = 0; i < log_count; i++) {
            put(t, "%s{\"t_s\":", i ? "," : "");
            put_number(t, fault_log[i].t_s);
            put(t, ",\"event\":\"%s\",\"wheel\":\"%s\",\"what\":\"%s\"}",
                fault_log[i].end ? "end" : "start", wheels[fault_log[i].wheel].name,
                fault_log[i].what);
        }
        put(t, "]}");
    } else if (strcmp(op, "inject") == 0) {
        handle_inject(request, t);
    } else {
        reply_error(t, "bad_request", "op", "expected one of inject, truth, faults, ping");
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Start-up                                                                                   */
/* ------------------------------------------------------------------------------------------ */

static int parse_numbers(const char *text, double *out, int count)
{
    int n = 0;
    const char *p = text;

    while (n < count) {
        char *end;

        out[n] = strtod(p, &end);
        if (end == p || !isfinite(out[n])) {
            return -1;
        }
        n++;
        p = end;
        if (*p == ',') {
            p++;
        } else {
            break;
        }
    }
    return *p == '\0' ? n : -1;
}

static void on_signal(int number)
{
    stop_signal = number;
}

static int open_can(const char *channel)
{
    struct ifreq ifr;
    struct sockaddr_can addr;
    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    int on = 1;

    if (fd < 0) {
        die(1, "cannot open a CAN socket: %s", strerror(errno));
    }
    memset(&ifr, 0, sizeof(ifr));
    snprintf(ifr.ifr_name, sizeof(ifr.ifr_name), "%s", channel);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        die(1, "no CAN interface %s: %s", channel, strerror(errno));
    }
    memset(&addr, 0, sizeof(addr));
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof(addr)) < 0) {
        die(1, "cannot bind to %s: %s", channel, strerror(errno));
    }
    (void)setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof(on));
    (void)fcntl(fd, F_SETFL, O_NONBLOCK);
    return fd;
}

static int open_control(const char *path)
{
    struct sockaddr_un addr;
    int fd = socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    mode_t old;

    if (fd < 0 || strlen(path) >= sizeof(addr.sun_path)) {
        die(1, "cannot create the control socket %s", path);
    }
    memset(&addr, 0, sizeof(addr));
    addr.sun_family = AF_UNIX;
    snprintf(addr.sun_path, sizeof(addr.sun_path), "%s", path);
    (void)unlink(path); /* a stale one */
    old = umask(0077);  /* mode 0600, set before listen() */
    if (bind(fd, (struct sockaddr *)&addr, sizeof(addr)) < 0 || listen(fd, MAX_CLIENTS) < 0) {
        die(1, "cannot listen on %s: %s", path, strerror(errno));
    }
    umask(old);
    return fd;
}

/* A frame from the bus and its receive time on the monotonic clock. */
static bool receive_frame(struct can_frame *frame, uint64_t *stamp_us)
{
    struct msghdr msg;
    struct iovec iov;
    char control[CMSG_SPACE(sizeof(struct timespec))];
    struct cmsghdr *cmsg;
    ssize_t n;
    uint64_t now_mono = mono_us();

    if (can_fd < 0) {
        return false;
    }
    memset(&msg, 0, sizeof(msg));
    iov.iov_base = frame;
    iov.iov_len = sizeof(*frame);
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control;
    msg.msg_controllen = sizeof(control);
    n = recvmsg(can_fd, &msg, 0);
    if (n != (ssize_t)sizeof(*frame)) {
        return false;
    }
    *stamp_us = now_mono;
    for (cmsg = CMSG_FIRSTHDR(&msg); cmsg != NULL; cmsg = CMSG_NXTHDR(&msg, cmsg)) {
        if (cmsg->cmsg_level == SOL_SOCKET && cmsg->cmsg_type == SCM_TIMESTAMPNS) {
            struct timespec ts;
            uint64_t stamp_real;
            uint64_t now_real = clock_us(CLOCK_REALTIME);

            memcpy(&ts, CMSG_DATA(cmsg), sizeof(ts));
            stamp_real = (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
            /* The kernel's stamp, mapped onto the monotonic clock; a stamp from the future or
             * older than a second is not plausible: the time of reading then. */
            if (stamp_real <= now_real && now_real - stamp_real < 1000000u) {
                *stamp_us = now_mono - (now_real - stamp_real);
            }
        }
    }
    return true;
}

int main(int argc, char **argv)
{
    const char *channel = NULL;
    const char *truth_path = NULL;
    const char *control_path = NULL;
    double truth_rate_hz = 100.0;
    double duration_s = -1.0;
    unsigned long seed = 0u;
    int wheel_count = 0;
    bool have_forward = false, have_firmware = false, have_motor = false;
    FILE *truth = NULL;
    int control_fd = -1;
    int clients[MAX_CLIENTS];
    int i;
    uint64_t next_truth, next_progress, end_us;
    struct sigaction action;
    static char buffer[REPLY_MAX];
    event_t latches[8];
    char latch_wheels[8][32];
    int latch_count = 0;

    motor_params = motor_default_params();
    for (i = 0; i < MAX_CLIENTS; i++) {
        clients[i] = -1;
    }
    for (i = 1; i < argc; i++) {
        const char *arg = argv[i];
        const char *value = i + 1 < argc ? argv[i + 1] : NULL;
        double v[12];

        if (value == NULL) {
            die(2, "%s needs a value", arg);
        }
        i++;
        if (strcmp(arg, "--channel") == 0) {
            channel = value;
        } else if (strcmp(arg, "--truth-log") == 0) {
            truth_path = value;
        } else if (strcmp(arg, "--control") == 0) {
            control_path = value;
        } else if (strcmp(arg, "--truth-rate") == 0) {
            if (parse_numbers(value, v, 1) != 1 || !(v[0] > 0.0)) {
                die(2, "--truth-rate: expected a rate > 0, got %s", value);
            }
            truth_rate_hz = v[0];
        } else if (strcmp(arg, "--duration") == 0) {
            if (parse_numbers(value, v, 1) != 1 || !(v[0] > 0.0)) {
                die(2, "--duration: expected seconds > 0, got %s", value);
            }
            duration_s = v[0];
        } else if (strcmp(arg, "--seed") == 0) {
            seed = strtoul(value, NULL, 10);
        } else if (strcmp(arg, "--wheel") == 0) {
            char name[32];
            const char *comma = strchr(value, ',');
            size_t length = comma == NULL ? 0u : (size_t)(comma - value);

            if (wheel_count == WHEELS || comma == NULL || length == 0u ||
                length >= sizeof(name) || parse_numbers(comma + 1, v, 3) != 3 || v[0] < 0.0 ||
                v[0] > 15.0 || (v[1] != 1.0 && v[1] != -1.0) || !(v[2] > 0.0)) {
                die(2, "--wheel: expected NAME,NODE_ID(0-15),DIRECTION(1|-1),COUNTS_PER_RAD, "
                       "four times; got %s", value);
            }
            memcpy(name, value, length);
            name[length] = '\0';
            snprintf(wheels[wheel_count].name, sizeof(wheels[wheel_count].name), "%s", name);
            wheels[wheel_count].node_id = (uint8_t)v[0];
            wheels[wheel_count].direction = v[1];
            wheels[wheel_count].motor.params.counts_per_wheel_rad = v[2];
            wheel_count++;
        } else if (strcmp(arg, "--forward") == 0) {
            int r;

            if (parse_numbers(value, v, 12) != 12) {
                die(2, "--forward: expected 12 numbers (T+, 3 x 4, by row), got %s", value);
            }
            for (r = 0; r < 12; r++) {
                forward[r / 4][r % 4] = v[r];
            }
            have_forward = true;
        } else if (strcmp(arg, "--firmware") == 0) {
            if (parse_numbers(value, v, 4) != 4 || !(v[0] > 0.0) || !(v[1] > 0.0) ||
                !(v[2] > 0.0)) {
                die(2, "--firmware: expected FEEDBACK_S,STATUS_S,TIMEOUT_S,DECEL, got %s", value);
            }
            firmware.feedback_period_us = (uint32_t)llround(v[0] * 1e6);
            firmware.status_period_us = (uint32_t)llround(v[1] * 1e6);
            firmware.command_timeout_us = (uint32_t)llround(v[2] * 1e6);
            firmware.stop_deceleration_radps2 = v[3];
            have_firmware = true;
        } else if (strcmp(arg, "--motor") == 0) {
            if (parse_numbers(value, v, 4) != 4 || !(v[0] > 0.0) || !(v[1] > 0.0) ||
                !(v[2] > 0.0) || v[3] < 0.0) {
                die(2, "--motor: expected TAU_S,MAX_ACCEL,MAX_SPEED,NOISE, got %s", value);
            }
            motor_params.time_constant_s = v[0];
            motor_params.max_accel_radps2 = v[1];
            motor_params.max_speed_radps = v[2];
            motor_params.velocity_noise_radps = v[3];
            have_motor = true;
        } else if (strcmp(arg, "--latch") == 0) {
            char copy[96];
            char *fields[4];
            int n = 0;
            char *save = NULL;
            char *token;

            snprintf(copy, sizeof(copy), "%s", value);
            for (token = strtok_r(copy, ",", &save); token != NULL && n < 4;
                 token = strtok_r(NULL, ",", &save)) {
                fields[n++] = token;
            }
            if (latch_count == 8 || n < 3) {
                die(2, "--latch: expected WHEEL,FLAG,AT_S[,DURATION_S], got %s", value);
            }
            memset(&latches[latch_count], 0, sizeof(latches[0]));
            snprintf(latch_wheels[latch_count], sizeof(latch_wheels[0]), "%s", fields[0]);
            latches[latch_count].fault = FAULT_LATCH;
            latches[latch_count].flag = flag_index(fields[1]);
            latches[latch_count].duration_s = n == 4 ? strtod(fields[3], NULL) : -1.0;
            latches[latch_count].at_us = (uint64_t)llround(strtod(fields[2], NULL) * 1e6);
            if (latches[latch_count].flag < 0) {
                die(2, "--latch: unknown flag %s", fields[1]);
            }
            latch_count++;
        } else {
            die(2, "unknown option %s", arg);
        }
    }
    if (channel == NULL || wheel_count != WHEELS || !have_forward || !have_firmware ||
        !have_motor) {
        die(2, "needs --channel, four --wheel, --forward, --firmware and --motor");
    }
    firmware.max_speed_radps = motor_params.max_speed_radps; /* the board's own clamp */
    firmware.firmware_minor = 0u;

    can_fd = strcmp(channel, "-") == 0 ? -1 : open_can(channel);
    if (truth_path != NULL && (truth = fopen(truth_path, "w")) == NULL) {
        die(1, "cannot write %s: %s", truth_path, strerror(errno));
    }
    if (control_path != NULL) {
        control_fd = open_control(control_path);
    }
    memset(&action, 0, sizeof(action));
    action.sa_handler = on_signal;
    sigaction(SIGINT, &action, NULL);
    sigaction(SIGTERM, &action, NULL);
    sigaction(SIGHUP, &action, NULL);
    signal(SIGPIPE, SIG_IGN);

    start_us = mono_us();
    world_us = start_us;
    for (i = 0; i < WHEELS; i++) {
        wheel_t *w = &wheels[i];
        board_hal_t hal;
        motor_params_t p = motor_params;

        p.counts_per_wheel_rad = w->motor.params.counts_per_wheel_rad;
        motor_init(&w->motor, &p, (uint64_t)seed * 16u + (uint64_t)i);
        hal.context = w;
        hal.can_send = hal_send;
        hal.motor_output = hal_motor;
        hal.encoder_counts = hal_counts;
        hal.encoder_velocity_radps = hal_velocity;
        hal.encoder_reset = hal_reset;
        hal.read_sensors = hal_sensors;
        hal.fault_causes = hal_causes;
        if (board_init(&w->board, w->node_id, &firmware, &hal) != BOARD_CONFIG_OK) {
            die(2, "the firmware configuration is out of the board's range");
        }
        board_boot(&w->board, (uint32_t)start_us);
    }
    for (i = 0; i < latch_count; i++) {
        latches[i].wheel = wheel_index(latch_wheels[i]);
        if (latches[i].wheel < -1) {
            die(2, "--latch: unknown wheel %s", latch_wheels[i]);
        }
        latches[i].kind = EVENT_START;
        latches[i].at_us += start_us;
        (void)schedule(&latches[i]);
    }
    fprintf(stderr,
            "board_host: simulating %d C boards on socketcan:%s (feedback every %g s, status "
            "every %g s)%s%s\n",
            WHEELS, channel, (double)firmware.feedback_period_us / 1e6,
            (double)firmware.status_period_us / 1e6, control_path ? ", control socket " : "",
            control_path ? control_path : "");
    step_boards(start_us);
    next_truth = start_us;
    next_progress = start_us + PROGRESS_EVERY_US;
    end_us = duration_s > 0.0 ? start_us + (uint64_t)llround(duration_s * 1e6) : UINT64_MAX;

    while (!stop_signal) {
        struct pollfd fds[2 + MAX_CLIENTS];
        int nfds = 0;
        uint64_t now = mono_us();
        uint64_t wake = start_us + ((now - start_us) / GRID_US + 1u) * GRID_US;
        struct timespec timeout;

        if (now >= end_us) {
            break;
        }
        if (can_fd >= 0) {
            fds[nfds].fd = can_fd;
            fds[nfds++].events = POLLIN;
        }
        if (control_fd >= 0) {
            fds[nfds].fd = control_fd;
            fds[nfds++].events = POLLIN;
            for (i = 0; i < MAX_CLIENTS; i++) {
                if (clients[i] >= 0) {
                    fds[nfds].fd = clients[i];
                    fds[nfds++].events = POLLIN;
                }
            }
        }
        timeout.tv_sec = 0;
        timeout.tv_nsec = (long)(wake - now) * 1000L;
        if (ppoll(fds, (nfds_t)nfds, &timeout, NULL) < 0 && errno != EINTR) {
            die(1, "poll: %s", strerror(errno));
        }
        /* Frames, each at its time on the bus. */
        for (;;) {
            struct can_frame frame;
            uint64_t stamp;

            if (!receive_frame(&frame, &stamp)) {
                break;
            }
            if ((frame.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0u) {
                continue;
            }
            frames_received++;
            if (stamp < world_us) {
                stamp = world_us;
            }
            advance_world(stamp);
            for (i = 0; i < WHEELS; i++) {
                (void)board_rx_push(&wheels[i].board, (uint32_t)stamp, frame.can_id & CAN_SFF_MASK,
                                    frame.data, frame.len > 8u ? (uint8_t)8u : frame.len);
                board_step(&wheels[i].board, (uint32_t)stamp);
            }
        }
        now = mono_us();
        advance_world(now);
        if (control_fd >= 0) {
            int client = accept4(control_fd, NULL, NULL, SOCK_NONBLOCK | SOCK_CLOEXEC);

            if (client >= 0) {
                for (i = 0; i < MAX_CLIENTS && clients[i] >= 0; i++) {
                }
                if (i < MAX_CLIENTS) {
                    clients[i] = client;
                } else {
                    close(client); /* busy */
                }
            }
            for (i = 0; i < MAX_CLIENTS; i++) {
                char request[REQUEST_MAX + 1];
                ssize_t n;

                if (clients[i] < 0) {
                    continue;
                }
                n = recv(clients[i], request, REQUEST_MAX, 0);
                if (n > 0) {
                    text_t reply = {buffer, sizeof(buffer), 0u};

                    request[n] = '\0';
                    handle_request(request, &reply);
                    (void)send(clients[i], buffer, reply.used, MSG_NOSIGNAL);
                } else if (n == 0 || (errno != EAGAIN && errno != EWOULDBLOCK)) {
                    close(clients[i]);
                    clients[i] = -1;
                }
            }
        }
        if (truth != NULL && now >= next_truth) {
            text_t line = {buffer, sizeof(buffer), 0u};

            put_truth(&line);
            fprintf(truth, "%s\n", buffer);
            fflush(truth);
            next_truth += (uint64_t)llround(1e6 / truth_rate_hz);
            if (next_truth <= now) { /* fell behind: skip, keep the phase */
                uint64_t period = (uint64_t)llround(1e6 / truth_rate_hz);

                next_truth += period * ((now - next_truth) / period + 1u);
            }
        }
        if (now >= next_progress) {
            next_progress += PROGRESS_EVERY_US;
            fprintf(stderr,
                    "board_host: t=%.1f s: %lu frames sent, %lu received, %lu send errors; pose "
                    "x=%.3f y=%.3f th=%.3f\n",
                    elapsed_s(now), frames_sent, frames_received, send_errors, pose_x, pose_y,
                    pose_theta);
        }
    }
    fprintf(stderr, "board_host: stopped: %lu frames sent, %lu received, %lu send errors\n",
            frames_sent, frames_received, send_errors);
    if (control_path != NULL) {
        (void)unlink(control_path);
    }
    if (truth != NULL) {
        fclose(truth);
    }
    if (can_fd >= 0) {
        close(can_fd);
    }
    return stop_signal == SIGINT ? 130 : 0;
}
