// protocol: the command lines of docs/protocol.md. Bytes are gathered into a bounded line
// (line_feed), a finished line is parsed into a Command (proto_parse) or a numbered error.
#pragma once
#include <stdint.h>
#include "config.h"
#include "error_codes.h"

#define X_ENUM(code, NAME, name, http) ERR_##NAME = code,
enum ErrorCode : uint8_t { ERR_NONE = 0, ERROR_TABLE(X_ENUM) };
#undef X_ENUM

enum CommandId : uint8_t { CMD_NONE, CMD_US, CMD_MOVE, CMD_IMU, CMD_STATUS, CMD_STOP, CMD_SERVO, CMD_CONSOLE };

#define PROTO_MAX_ARGS 6

struct Command {
  uint8_t id;
  uint8_t argc;                   // arguments given (before defaults)
  int16_t arg[PROTO_MAX_ARGS];    // defaults filled in; magnitudes over 32767 saturate (all out of range)
};

// Parses one line (without its terminator, NUL-terminated as line_feed leaves it in LineBuffer.buf; line_feed
// refuses a NUL inside a line). Returns ERR_NONE and fills cmd, or an error code.
uint8_t proto_parse(const char *line, Command *cmd);
const char *proto_command_name(uint8_t id);  // "US", "MOVE", ... (host tests, RAM string)

// Line assembly: feed bytes; LINE_READY when a line ends (text in buf, len bytes, NUL added),
// LINE_ERROR when it ends but was too long or held a bad byte (error in .error), else LINE_MORE.
enum LineState : uint8_t { LINE_MORE, LINE_READY, LINE_ERROR };

struct LineBuffer {
  char buf[LINE_MAX + 2];  // LINE_MAX bytes, then a CR that may be the terminator's, or the NUL added at the end
  uint8_t len;
  uint8_t error;     // ERR_LINE_TOO_LONG (already while the line is too long) or ERR_BAD_CHARACTER (at its end)
};

void line_reset(LineBuffer *lb);
uint8_t line_feed(LineBuffer *lb, uint8_t byte);
