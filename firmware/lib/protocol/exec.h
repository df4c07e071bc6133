// exec: the interface between the line sources (consoles, REST server) and the command executor
// in main.cpp, so each source can be tested with its own executor.
#pragma once
#include <stdint.h>
#include "protocol.h"
#include "reply.h"

enum Origin : uint8_t { ORIGIN_USB, ORIGIN_SERIAL1, ORIGIN_REST };

#define EXEC_DEFERRED 0  // a MOVE started: its reply comes later (exec_deferred_reply)

// Runs one finished line (state LINE_READY, or LINE_ERROR with the error in line->error) and
// writes its JSON reply into r. Returns the HTTP status of the reply, or EXEC_DEFERRED.
typedef uint16_t (*ExecFn)(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r);
