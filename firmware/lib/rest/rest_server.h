// rest_server: the REST server on the Bridge link. It keeps the link up (start-up, listen on BRIDGE_PORT), accepts
// clients, reads one "<path>\r\n" line from each, and writes "Status:" header block + JSON in one
// `l` packet, then closes the client. A deferred reply (MOVE) gets its header at once, a space every
// BRIDGE_KEEPALIVE_MS, and its JSON when done; other clients are served meanwhile (STOP, STATUS).
#pragma once
#include <stdint.h>
#include <stdbool.h>
#include "line_exec.h"

#define REST_REPLY_MAX 300  // header block (<= 48) + the longest reply (STATUS)

// The REST server's two calls into the program that links it (firmware/src/main.cpp: the executor and the reply
// of a MOVE it started; the native tests and the fuzzer: their own). NOTE: resolved by the linker, not through
// function pointers kept in RAM (50 B less flash).
// rest_exec: an ExecFn (line_exec.h) for the line of a client.
uint16_t rest_exec(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r);
// rest_deferred: writes the deferred reply into r and returns true once the deferred command has finished.
bool rest_deferred(Reply *r);

void rest_init(void);
void rest_poll(void);
bool rest_listening(void);
