/*
 * CRC-8 SAE J1850 and the alive counter of the mecanum-drive protocol (see mecanum_e2e.h).
 * Bitwise CRC: 8 shifts per byte, a few hundred cycles per frame on a Cortex-M; a 256-byte
 * table built from MECANUM_CRC8_POLY is a drop-in replacement where that matters.
 */

#include "mecanum_e2e.h"

#include "mecanum_protocol.h"

uint8_t mecanum_crc8_j1850_update(uint8_t reg, const uint8_t *data, size_t length)
{
    size_t i;
    int bit;

    for (i = 0u; i < length; i++) {
        reg ^= data[i];
        for (bit = 0; bit < 8; bit++) {
            if ((reg & 0x80u) != 0u) {
                reg = (uint8_t)((reg << 1) ^ MECANUM_CRC8_POLY);
            } else {
                reg = (uint8_t)(reg << 1);
            }
        }
    }

    return reg;
}

uint8_t mecanum_crc8_j1850(const uint8_t *data, size_t length)
{
    return (uint8_t)(mecanum_crc8_j1850_update(MECANUM_CRC8_INIT, data, length) ^
                     MECANUM_CRC8_XOROUT);
}

uint8_t mecanum_e2e_crc(uint32_t frame_id, const uint8_t *data, size_t length, size_t crc_byte)
{
    uint8_t data_id[2];
    uint8_t reg;

    data_id[0] = (uint8_t)(frame_id & 0xFFu);
    data_id[1] = (uint8_t)((frame_id >> 8) & 0xFFu);
    reg = mecanum_crc8_j1850_update(MECANUM_CRC8_INIT, data_id, sizeof(data_id));
    if (crc_byte < length) {
        reg = mecanum_crc8_j1850_update(reg, data, crc_byte);
        reg = mecanum_crc8_j1850_update(reg, &data[crc_byte + 1u], length - crc_byte - 1u);
    } else {
        reg = mecanum_crc8_j1850_update(reg, data, length);
    }

    return (uint8_t)(reg ^ MECANUM_CRC8_XOROUT);
}

bool mecanum_e2e_check(uint32_t frame_id, const uint8_t *data, size_t length, size_t crc_byte)
{
    if (crc_byte >= length) {
        return false;
    }

    return data[crc_byte] == mecanum_e2e_crc(frame_id, data, length, crc_byte);
}

void mecanum_e2e_protect(uint32_t frame_id, uint8_t *data, size_t length, size_t crc_byte)
{
    if (crc_byte < length) {
        data[crc_byte] = mecanum_e2e_crc(frame_id, data, length, crc_byte);
    }
}

void mecanum_counter_reset(mecanum_counter_checker_t *checker)
{
    checker->last = 0u;
    checker->valid = false;
}

mecanum_counter_status_t mecanum_counter_check(mecanum_counter_checker_t *checker,
                                               uint8_t counter,
                                               uint8_t *skipped)
{
    mecanum_counter_status_t status;

    if (skipped != NULL) {
        *skipped = 0u;
    }
    if (counter >= MECANUM_COUNTER_MODULUS) {
        return MECANUM_COUNTER_REPEATED;
    }
    if (!checker->valid) {
        status = MECANUM_COUNTER_FIRST;
    } else {
        uint8_t difference = (uint8_t)((counter + MECANUM_COUNTER_MODULUS - checker->last) %
                                       MECANUM_COUNTER_MODULUS);
        if (difference == 0u) {
            return MECANUM_COUNTER_REPEATED;
        }
        if (difference == 1u) {
            status = MECANUM_COUNTER_FRESH;
        } else {
            status = MECANUM_COUNTER_SKIPPED;
            if (skipped != NULL) {
                *skipped = (uint8_t)(difference - 1u);
            }
        }
    }
    checker->last = counter;
    checker->valid = true;

    return status;
}

bool mecanum_counter_accepted(mecanum_counter_status_t status)
{
    return status != MECANUM_COUNTER_REPEATED;
}

uint8_t mecanum_counter_next(uint8_t *counter)
{
    uint8_t value = *counter;

    *counter = (uint8_t)((value + 1u) % MECANUM_COUNTER_MODULUS);

    return value;
}
