/*
 * Checks the generated C codec and mecanum_e2e.c against the shared test vectors
 * (../vectors/mecanum_vectors.json, as C data in mecanum_vectors.h).  For every valid vector:
 * the id belongs to the message, the length is the DLC, the CRC checks, unpack gives the
 * expected raw signals, every signal is in range and survives decode/encode, pack gives the
 * same bytes, and pack + mecanum_e2e_protect() gives the same CRC.  Every invalid vector must
 * fail the check it was built for.  Every scaled-signal vector (half-LSB ties, saturation ends,
 * the sign boundary) must encode to its raw value.  Plus the CRC check value and the counter
 * rules.
 *
 * Build (the test suite does this, tests/test_protocol_c.py):
 *   cc -std=c99 -Wall -Wextra -Werror -I. mecanum.c mecanum_e2e.c test_vectors.c -lm
 * Exit status 0 when everything passes; one line per failure on stderr.
 */

#include <stdio.h>
#include <string.h>

#include "mecanum.h"
#include "mecanum_e2e.h"
#include "mecanum_protocol.h"
#include "mecanum_vectors.h"

#define COUNT(array) (sizeof(array) / sizeof((array)[0]))

static int failures = 0;
static int checks = 0;

static void expect(bool ok, const char *name, const char *what)
{
    checks++;
    if (!ok) {
        failures++;
        fprintf(stderr, "FAIL %s: %s\n", name, what);
    }
}

/* The message an id belongs to, or -1 (the receiver's id filter). */
static int message_of(uint32_t frame_id)
{
    size_t i;

    for (i = 0u; i < COUNT(mecanum_vector_messages); i++) {
        const struct mecanum_vector_message *m = &mecanum_vector_messages[i];

        if (frame_id == m->base_id ||
            (m->per_node && frame_id > m->base_id &&
             frame_id <= MECANUM_FRAME_ID(m->base_id, MECANUM_NODE_ID_MAX))) {
            return (int)i;
        }
    }

    return -1;
}

static void check_valid(const struct mecanum_vector *v)
{
    const struct mecanum_vector_message *m = &mecanum_vector_messages[v->message];
    union mecanum_vector_any decoded;
    uint8_t packed[8];
    int size;

    expect(message_of(v->frame_id) == (int)v->message, v->name, "id maps to its message");
    expect(v->length == m->length, v->name, "length is the DLC");
    expect(mecanum_e2e_check(v->frame_id, v->data, v->length, m->crc_byte), v->name,
           "CRC checks");
    expect(mecanum_e2e_crc(v->frame_id, v->data, v->length, m->crc_byte) ==
               v->data[m->crc_byte],
           v->name, "mecanum_e2e_crc() equals the CRC byte");
    memset(&decoded, 0xA5, sizeof(decoded));
    expect(m->unpack(&decoded, v->data, v->length) == 0, v->name, "unpack succeeds");
    expect(m->equal(&decoded, v->expected), v->name, "unpack gives the expected signals");
    expect(m->in_range(&decoded), v->name, "every signal is in range");
    expect(m->physical_round_trip(&decoded), v->name, "decode/encode keeps every raw value");
    memset(packed, 0xA5, sizeof(packed));
    size = m->pack(packed, v->expected, sizeof(packed));
    expect(size == (int)v->length, v->name, "pack returns the DLC");
    expect(memcmp(packed, v->data, v->length) == 0, v->name, "pack gives the same bytes");
    packed[m->crc_byte] = 0u;
    mecanum_e2e_protect(v->frame_id, packed, v->length, m->crc_byte);
    expect(memcmp(packed, v->data, v->length) == 0, v->name, "protect writes the same CRC");
}

static void check_invalid(const struct mecanum_invalid_vector *v)
{
    union mecanum_vector_any decoded;
    const struct mecanum_vector_message *m;
    int index = message_of(v->frame_id);

    if (v->check == 'u') {
        expect(index < 0, v->name, "unknown id is not accepted");
        return;
    }
    expect(index >= 0, v->name, "id is known");
    if (index < 0) {
        return;
    }
    m = &mecanum_vector_messages[index];
    switch (v->check) {
    case 'l':
        expect(v->length != m->length, v->name, "length check rejects it");
        break;
    case 'c':
        expect(v->length == m->length, v->name, "length is right");
        expect(!mecanum_e2e_check(v->frame_id, v->data, v->length, m->crc_byte), v->name,
               "CRC check rejects it");
        break;
    case 'r':
        expect(mecanum_e2e_check(v->frame_id, v->data, v->length, m->crc_byte), v->name,
               "CRC checks");
        expect(m->unpack(&decoded, v->data, v->length) == 0, v->name, "unpack succeeds");
        expect(!m->in_range(&decoded), v->name, "range check rejects it");
        break;
    default:
        expect(false, v->name, "known check kind");
    }
}

static void check_scaled(const struct mecanum_scaled_vector *v)
{
    long raw = v->encode(v->value);

    if (raw != v->raw) {
        fprintf(stderr, "FAIL %s: %.17g encodes to %ld, expected %ld\n", v->name, v->value, raw,
                v->raw);
    }
    expect(raw == v->raw, v->name, "encodes to the raw value of the rounding rule");
}

static void check_crc(void)
{
    static const uint8_t text[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    static const uint8_t frame[] = {0x00u, 0x15u, 0xE8u, 0x03u};

    expect(mecanum_crc8_j1850(text, sizeof(text)) == 0x4Bu, "crc", "check value 0x4B");
    expect(mecanum_crc8_j1850(NULL, 0u) == 0x00u, "crc", "empty input gives 0x00");
    expect(mecanum_e2e_crc(0x22u, frame, sizeof(frame), 0u) ==
               mecanum_e2e_crc(0x22u, frame, sizeof(frame), 0u),
           "crc", "deterministic");
    expect(mecanum_e2e_crc(0x22u, frame, sizeof(frame), 0u) !=
               mecanum_e2e_crc(0x23u, frame, sizeof(frame), 0u),
           "crc", "the data id is covered");
}

static void check_counter(void)
{
    mecanum_counter_checker_t checker;
    uint8_t skipped = 99u;
    uint8_t sender = 14u;

    mecanum_counter_reset(&checker);
    expect(mecanum_counter_check(&checker, 7u, &skipped) == MECANUM_COUNTER_FIRST, "counter",
           "first frame is FIRST");
    expect(mecanum_counter_check(&checker, 8u, &skipped) == MECANUM_COUNTER_FRESH, "counter",
           "+1 is FRESH");
    expect(mecanum_counter_check(&checker, 8u, &skipped) == MECANUM_COUNTER_REPEATED, "counter",
           "same is REPEATED");
    expect(!mecanum_counter_accepted(MECANUM_COUNTER_REPEATED), "counter", "REPEATED ignored");
    expect(mecanum_counter_check(&checker, 11u, &skipped) == MECANUM_COUNTER_SKIPPED &&
               skipped == 2u,
           "counter", "+3 is SKIPPED 2");
    expect(mecanum_counter_check(&checker, 15u, &skipped) == MECANUM_COUNTER_SKIPPED &&
               skipped == 3u,
           "counter", "+4 is SKIPPED 3");
    expect(mecanum_counter_check(&checker, 0u, &skipped) == MECANUM_COUNTER_FRESH &&
               skipped == 0u,
           "counter", "15 -> 0 wraps FRESH");
    expect(mecanum_counter_check(&checker, 15u, &skipped) == MECANUM_COUNTER_SKIPPED &&
               skipped == 14u,
           "counter", "0 -> 15 is SKIPPED 14");
    expect(mecanum_counter_check(&checker, 16u, NULL) == MECANUM_COUNTER_REPEATED, "counter",
           "out-of-range counter is ignored");
    mecanum_counter_reset(&checker);
    expect(mecanum_counter_check(&checker, 15u, NULL) == MECANUM_COUNTER_FIRST, "counter",
           "reset makes FIRST again");
    expect(mecanum_counter_next(&sender) == 14u && mecanum_counter_next(&sender) == 15u &&
               mecanum_counter_next(&sender) == 0u,
           "counter", "sender wraps 15 -> 0");
}

int main(void)
{
    size_t i;

    check_crc();
    check_counter();
    for (i = 0u; i < COUNT(mecanum_vectors); i++) {
        check_valid(&mecanum_vectors[i]);
    }
    for (i = 0u; i < COUNT(mecanum_scaled_vectors); i++) {
        check_scaled(&mecanum_scaled_vectors[i]);
    }
    for (i = 0u; i < COUNT(mecanum_invalid_vectors); i++) {
        check_invalid(&mecanum_invalid_vectors[i]);
    }
    printf("test_vectors: %u vectors, %u scaled values, %u invalid frames, %d checks, "
           "%d failures\n",
           (unsigned)COUNT(mecanum_vectors), (unsigned)COUNT(mecanum_scaled_vectors),
           (unsigned)COUNT(mecanum_invalid_vectors), checks, failures);

    return failures == 0 ? 0 : 1;
}
