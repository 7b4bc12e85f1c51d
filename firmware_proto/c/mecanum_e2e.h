/*
 * End-to-end protection of the mecanum-drive wheel-board protocol: CRC-8 SAE J1850 and the
 * 4-bit alive counter.  Hand-written; goes with the generated mecanum.h / mecanum_protocol.h.
 *
 * CRC: polynomial 0x1D, initial value 0xFF, final XOR 0xFF, not reflected; the check value of
 * ASCII "123456789" is 0x4B.  A frame's CRC covers the data id first, the 11-bit frame id as
 * two bytes little-endian (id & 0xFF, id >> 8), then every payload byte except the CRC byte
 * (MECANUM_<MSG>_CRC_BYTE), in order, as in AUTOSAR E2E profiles 1/11.
 *
 * Alive counter: d = (new - last) mod MECANUM_COUNTER_MODULUS classifies a frame: d = 0
 * REPEATED (ignore it, count it), d = 1 FRESH, d > 1 SKIPPED d - 1 frames (accept it); the
 * first frame after a reset (power-up, arming, ClearFaults) is FIRST, accepted with any
 * counter.  See firmware_proto/README.md, "Frame checks".
 */

#ifndef MECANUM_E2E_H
#define MECANUM_E2E_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define MECANUM_CRC8_POLY (0x1Du)
#define MECANUM_CRC8_INIT (0xFFu)
#define MECANUM_CRC8_XOROUT (0xFFu)

/* CRC-8 SAE J1850 of data[0..length-1] (initial value and final XOR applied). */
uint8_t mecanum_crc8_j1850(const uint8_t *data, size_t length);

/* Feed bytes into a CRC register: no initial value, no final XOR (for chaining). */
uint8_t mecanum_crc8_j1850_update(uint8_t reg, const uint8_t *data, size_t length);

/* The CRC a frame must carry: data id (frame_id, 2 bytes LE), then data[] without crc_byte. */
uint8_t mecanum_e2e_crc(uint32_t frame_id, const uint8_t *data, size_t length, size_t crc_byte);

/* True when data[crc_byte] holds the right CRC.  Check the length (MECANUM_<MSG>_LENGTH)
 * before, and the alive counter after. */
bool mecanum_e2e_check(uint32_t frame_id, const uint8_t *data, size_t length, size_t crc_byte);

/* Write the CRC into data[crc_byte] of a packed frame (after mecanum_<msg>_pack()). */
void mecanum_e2e_protect(uint32_t frame_id, uint8_t *data, size_t length, size_t crc_byte);

typedef enum {
    MECANUM_COUNTER_FIRST = 0,
    MECANUM_COUNTER_FRESH = 1,
    MECANUM_COUNTER_REPEATED = 2,
    MECANUM_COUNTER_SKIPPED = 3
} mecanum_counter_status_t;

/* One receiver-side counter stream (one message type from one sender). */
typedef struct {
    uint8_t last;
    bool valid;
} mecanum_counter_checker_t;

/* Forget the last counter: the next frame is FIRST. */
void mecanum_counter_reset(mecanum_counter_checker_t *checker);

/* Classify a received counter; unless REPEATED, remember it.  *skipped (may be NULL) gets the
 * number of frames missed (0 unless SKIPPED).  A counter >= MECANUM_COUNTER_MODULUS is
 * reported as REPEATED, so that the frame is ignored. */
mecanum_counter_status_t mecanum_counter_check(mecanum_counter_checker_t *checker,
                                               uint8_t counter,
                                               uint8_t *skipped);

/* True unless the frame must be ignored (REPEATED). */
bool mecanum_counter_accepted(mecanum_counter_status_t status);

/* A sender's counter: returns *counter and advances it (0, 1, ..., 15, 0, ...). */
uint8_t mecanum_counter_next(uint8_t *counter);

#endif
