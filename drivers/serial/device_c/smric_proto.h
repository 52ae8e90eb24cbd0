/*
 * smric serial protocol, device side: portable C99 reference implementation.
 *
 * No OS calls, no dynamic allocation, no global state: every object lives in storage the
 * caller provides, time is passed in (microseconds, wrapping uint32).  Drop smric_proto.h and
 * smric_proto.c into a firmware project; call smric_device_receive() with bytes from the UART,
 * smric_device_tick() every control period, smric_device_sample() when a new encoder reading
 * is due, smric_device_heartbeat() every SMRIC_HEARTBEAT_INTERVAL_US, and send what they return.
 * Apply smric_device_output() to the actuators.
 *
 * Wire format (docs/serial-protocol.md is the full description):
 *   frame  = COBS(header || payload || crc16_le) 0x00
 *   header = version:u8 type:u8 seq:u16le length:u8
 *   crc16  = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0)
 */
#ifndef SMRIC_PROTO_H
#define SMRIC_PROTO_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SMRIC_PROTOCOL_VERSION 1u
#define SMRIC_HEADER_SIZE 5u
#define SMRIC_CRC_SIZE 2u
#define SMRIC_MAX_PAYLOAD 64u
#define SMRIC_MAX_ERROR_TEXT (SMRIC_MAX_PAYLOAD - 3u)
#define SMRIC_MAX_RAW (SMRIC_HEADER_SIZE + SMRIC_MAX_PAYLOAD + SMRIC_CRC_SIZE)
#define SMRIC_MAX_ENCODED (SMRIC_MAX_RAW + (SMRIC_MAX_RAW + 253u) / 254u)
/* Longest frame on the wire, delimiter included: size TX buffers in multiples of this. */
#define SMRIC_MAX_WIRE (SMRIC_MAX_ENCODED + 1u)
#define SMRIC_COMMAND_SCALE 32767
#define SMRIC_HEARTBEAT_INTERVAL_US 100000u
#define SMRIC_PERIOD_US_MIN 100u
#define SMRIC_PERIOD_US_MAX 1000000u
#define SMRIC_WATCHDOG_MS_MIN 1u
#define SMRIC_WATCHDOG_MS_MAX 60000u

enum smric_type {
    SMRIC_HELLO = 0x01,
    SMRIC_HELLO_ACK = 0x02,
    SMRIC_CONFIGURE = 0x03,
    SMRIC_COMMAND = 0x04,
    SMRIC_SAMPLE = 0x05,
    SMRIC_HEARTBEAT = 0x06,
    SMRIC_ERROR = 0x07
};

enum smric_error_code {
    SMRIC_ERR_VERSION = 1,    /* detail: the sender's protocol version */
    SMRIC_ERR_NOT_READY = 2,  /* detail: the message type refused */
    SMRIC_ERR_BAD_CONFIG = 3, /* detail: 0 period, 1 watchdog */
    SMRIC_ERR_BAD_LENGTH = 4, /* detail: the message type */
    SMRIC_ERR_SENSOR = 5,     /* detail: device specific */
    SMRIC_ERR_WATCHDOG = 6    /* detail: ms since the last command (saturated) */
};

enum smric_state { SMRIC_IDLE = 0, SMRIC_READY = 1, SMRIC_RUNNING = 2, SMRIC_SAFE = 3 };

/* Result of smric_parse_frame (why a frame was dropped). */
enum smric_parse {
    SMRIC_PARSE_OK = 0,
    SMRIC_PARSE_BAD_COBS,
    SMRIC_PARSE_BAD_CRC,
    SMRIC_PARSE_BAD_LENGTH,
    SMRIC_PARSE_UNKNOWN_TYPE,
    SMRIC_PARSE_BAD_VERSION
};

typedef struct { uint8_t version; uint32_t host_id; uint8_t host_name[16]; } smric_hello_t;
typedef struct { uint8_t version; uint32_t device_id; uint32_t counts_per_rev; uint16_t sample_rate_hz; } smric_hello_ack_t;
typedef struct { uint32_t period_us; uint16_t watchdog_ms; } smric_configure_t;
typedef struct { int16_t q[3]; } smric_command_t; /* u_i = q_i / 32767 MU */
typedef struct { int32_t theta; int32_t psi; uint32_t time_us; uint16_t cmd_seq; uint8_t status; } smric_sample_t;
typedef struct { uint8_t state; uint32_t time_us; } smric_heartbeat_t;
typedef struct { uint8_t code; uint16_t detail; uint8_t text_len; uint8_t text[SMRIC_MAX_ERROR_TEXT]; } smric_error_t;

typedef struct {
    uint8_t version;
    uint8_t type;
    uint16_t seq;
    union {
        smric_hello_t hello;
        smric_hello_ack_t hello_ack;
        smric_configure_t configure;
        smric_command_t command;
        smric_sample_t sample;
        smric_heartbeat_t heartbeat;
        smric_error_t error;
    } m;
} smric_frame_t;

/* Streaming decoder: one byte at a time; counts what it drops. */
typedef struct {
    uint8_t buf[SMRIC_MAX_ENCODED];
    size_t n;
    uint8_t skipping;
    uint8_t version;
    uint32_t frames, bad_cobs, bad_crc, bad_length, unknown_type, bad_version;
} smric_decoder_t;

/* 16-bit sequence classification (see smric_tracker_accept). */
typedef struct {
    uint16_t last;
    uint8_t has_last;
    uint8_t stale_run;
    uint8_t resync_after;
    uint32_t repeated, stale, skipped, lost, resyncs;
} smric_tracker_t;

typedef struct {
    uint8_t version;
    uint32_t device_id, counts_per_rev;
    uint16_t sample_rate_hz;
    uint8_t state;
    uint32_t period_us;
    uint16_t watchdog_ms;
    smric_command_t cmd;
    uint16_t cmd_seq;
    uint32_t last_cmd_us;
    uint16_t tx_seq;
    uint32_t watchdog_trips, commands, tx_dropped;
    smric_decoder_t dec;
    smric_tracker_t trk;
} smric_device_t;

/* CRC-16/CCITT-FALSE; start with crc = 0xFFFF.  Check: "123456789" -> 0x29B1. */
uint16_t smric_crc16(const uint8_t *data, size_t len, uint16_t crc);

/* COBS encode len bytes; returns the encoded length (no delimiter), 0 if cap is too small. */
size_t smric_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);
/* COBS decode (input without delimiter); returns 0 and sets *out_len, or -1 if malformed/too long. */
int smric_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap, size_t *out_len);

/* Payload bytes of a frame's message; returns the payload length. */
size_t smric_pack_payload(const smric_frame_t *f, uint8_t *payload);
/* A frame on the wire (COBS + 0x00); returns its length, 0 if cap < needed. */
size_t smric_encode_frame(const smric_frame_t *f, uint8_t *out, size_t cap);
/* Parse a COBS-decoded frame; version = the agreed one (HELLO, HELLO_ACK, ERROR accepted in any). */
enum smric_parse smric_parse_frame(const uint8_t *raw, size_t len, uint8_t version, smric_frame_t *f);

void smric_decoder_init(smric_decoder_t *d, uint8_t version);
/* Feed one byte; returns 1 when *out holds a newly accepted frame. */
int smric_decoder_feed(smric_decoder_t *d, uint8_t byte, smric_frame_t *out);

void smric_tracker_init(smric_tracker_t *t, uint8_t resync_after);
void smric_tracker_reset(smric_tracker_t *t);
/* 1 if seq is new (next, or after a skip), 0 if repeated or stale (drop the frame). */
int smric_tracker_accept(smric_tracker_t *t, uint16_t seq);

/* MU <-> wire int16 (clamped; ties away from zero; NaN -> 0). */
int16_t smric_mu_to_q(float u);
float smric_q_to_mu(int16_t q);

void smric_device_init(smric_device_t *dev, uint32_t device_id, uint32_t counts_per_rev, uint16_t sample_rate_hz);
/* Host bytes in; replies out.  cap >= (len / 9 + 2) * SMRIC_MAX_WIRE never drops a reply. */
size_t smric_device_receive(smric_device_t *dev, const uint8_t *data, size_t len, uint32_t now_us, uint8_t *out, size_t cap);
/* Watchdog: returns an ERROR WATCHDOG frame when it trips (outputs go to zero). */
size_t smric_device_tick(smric_device_t *dev, uint32_t now_us, uint8_t *out, size_t cap);
/* A SAMPLE frame (0 bytes before CONFIGURE). */
size_t smric_device_sample(smric_device_t *dev, int32_t theta, int32_t psi, uint8_t status, uint32_t now_us, uint8_t *out, size_t cap);
size_t smric_device_heartbeat(smric_device_t *dev, uint32_t now_us, uint8_t *out, size_t cap);
/* The command to apply: the last one while RUNNING, else zeros. */
void smric_device_output(const smric_device_t *dev, int16_t q[3]);

#ifdef __cplusplus
}
#endif
#endif /* SMRIC_PROTO_H */
