// exec: see exec.h. One handler per command, in the order of the parser's command ids.
#include "exec.h"
#include <string.h>
#include "config.h"
#include "gait.h"
#include "hal.h"
#include "imu.h"
#include "bridge.h"
#include "servo.h"
#include "sonar.h"

static_assert(ERR_IMU_STUCK - ERR_IMU_ABSENT == IMU_STUCK - IMU_ABSENT &&
                  ERR_IMU_BAD_ID - ERR_IMU_ABSENT == IMU_BAD_ID - IMU_ABSENT,
              "the IMU errors of docs/errors.csv follow the order of ImuStatus");

// The executor's state, one struct (its fields are reached from one address: less flash than separate variables).
static struct {
  bool serial1_console;     // Serial1 is a line console (since reset)
  uint8_t last_err;
  uint8_t move_owner;       // exec_init: ORIGIN_NONE
  bool move_ended;          // the gait ended; its reply is not sent yet
  uint8_t line_origin;      // of the line being run
} x;

void exec_init(bool serial1_is_console) {
  x.serial1_console = serial1_is_console;
  x.move_owner = ORIGIN_NONE;
  HAL_ZERO_AGAIN(x.last_err = 0; x.move_ended = false;)
}

// NOTE: out of line: inlined by LTO it made the firmware larger (the sweep in docs/firmware.md).
__attribute__((noinline)) uint8_t exec_stored_console(void) {
  uint8_t v = hal_eeprom_read(EEPROM_CONSOLE_ADDR);
  return (v & 0xF0) == EEPROM_CONSOLE_MAGIC ? (uint8_t)(v & 1) : 0;
}

// ---- the handlers: arguments checked by the parser (count, ranges, defaults filled in) ----
// Each writes its reply into r and returns ERR_NONE, or an error (r is then replaced by the error reply).

static uint8_t run_us(const Command *c, Reply *r) {
  int16_t mm[SONAR_MAX_READINGS];
  uint8_t n = (uint8_t)c->arg[1];
  for (uint8_t i = 0; i < n; i++) {
    // NOTE: the ping gaps keep the last MOVE's yaw sum sampling: a US sent right after a MOVE's reply falls in the
    // sum's settling, and a sum left unsampled there would hold its last rate (the gait's end wobble) to its end.
    while (!sonar_ready()) {
      hal_wdt_pet();
      imu_yaw_poll(hal_millis());
    }
    mm[i] = sonar_ping((uint8_t)c->arg[0]);
    if (mm[i] == SONAR_STUCK) return ERR_ECHO_STUCK;
  }
  reply_us(r, (uint8_t)c->arg[0], mm, n);
  return ERR_NONE;
}

static uint8_t run_move(const Command *c, Reply *) {
  GaitMove m = {(int8_t)c->arg[0], (int8_t)c->arg[1], (int8_t)c->arg[2],
                (uint8_t)c->arg[3], (uint8_t)c->arg[4], (uint8_t)c->arg[5]};
  x.move_owner = x.line_origin;
  x.move_ended = false;
  uint32_t now = hal_millis();
  gait_start(&m, now);
  imu_yaw_start(now);
  return ERR_NONE;
}

static uint8_t run_imu(const Command *, Reply *r) {
  ImuReading m;  // NOTE: imu_read fills every field when it succeeds
  uint8_t e = imu_read(&m);
  if (e != IMU_OK) return (uint8_t)(ERR_IMU_ABSENT - IMU_ABSENT + e);
  reply_imu(r, &m);
  return ERR_NONE;
}

static uint8_t run_status(const Command *, Reply *r) {
  const BridgeStats *ls = bridge_stats();
  StatusData s;
  s.up_ms = hal_millis();
  s.reset_flags = hal_reset_flags();
  s.ram_free = hal_free_ram();
  s.moving = gait_running();
  for (uint8_t i = 0; i < SERVO_COUNT; i++) s.servo_us[i] = servo_pos_us(i);
  s.link_up = !x.serial1_console && bridge_up();
  // NOTE: one copy of the five counters, not five (about 100 B less flash); their order is the reply's.
  static_assert(sizeof *ls == 5 * sizeof(uint32_t), "BridgeStats: rx, tx, crc, retry, restart as StatusData");
  memcpy(&s.rx, ls, sizeof *ls);
  s.err = x.last_err;
  reply_status(r, &s);
  return ERR_NONE;
}

static uint8_t run_stop(const Command *, Reply *r) {
  HAL_SAVE_ALL();  // NOTE: -12 B (hal.h)
  uint32_t now = hal_millis();
  bool was = gait_stop(now);
  if (was) x.move_ended = true;
  imu_yaw_stop(now);
  reply_stop(r, was);
  return ERR_NONE;
}

static uint8_t run_servo(const Command *c, Reply *r) {
  uint8_t i = (uint8_t)c->arg[0];
  if (c->argc == 2) servo_set_target(i, (uint16_t)c->arg[1]);
  reply_servo(r, i, c->argc == 2 ? servo_target_us(i) : servo_pos_us(i));
  return ERR_NONE;
}

static uint8_t run_console(const Command *c, Reply *r) {
  if (c->argc == 1 && !hal_eeprom_write(EEPROM_CONSOLE_ADDR, (uint8_t)(EEPROM_CONSOLE_MAGIC | c->arg[0])))
    return ERR_EEPROM_WRITE;
  reply_console(r, exec_stored_console(), x.serial1_console ? 1 : 0);
  return ERR_NONE;
}

typedef uint8_t (*Handler)(const Command *c, Reply *r);
struct Row {
  Handler run;
  bool while_moving;  // taken while a gait runs; anything else is answered busy
};
// NOTE: in the order of CommandId (protocol.h).
static const Row rows[] PROGMEM = {
    {run_us, false},    {run_move, false}, {run_imu, true},      {run_status, true},
    {run_stop, true},   {run_servo, false}, {run_console, false}};
static_assert(sizeof rows / sizeof rows[0] == CMD_CONSOLE, "one row per command of protocol.h");

uint16_t exec_line(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r) {
  HAL_SAVE_ALL();  // NOTE: the parser inlined here uses r2..r17 but two: -64 B (hal.h)
  Command cmd;  // NOTE: proto_parse clears it
  uint8_t err = state == LINE_ERROR ? line->error : proto_parse(line->buf, &cmd);
  if (!err) {
    const Row *row = &rows[cmd.id - 1];
    if (gait_running() && !pgm_read_byte(&row->while_moving)) err = ERR_BUSY;
    x.line_origin = origin;
    if (!err) err = ((Handler)pgm_read_ptr(&row->run))(&cmd, r);
  }
  if (err) {
    x.last_err = err;
    r->len = 0;  // NOTE: a reply cut short by an error is replaced, never mixed
    reply_error(r, err);
    return error_http(err);
  }
  return cmd.id == CMD_MOVE ? EXEC_DEFERRED : 200;
}

void exec_poll(void) {
  uint32_t now = hal_millis();
  if (gait_poll(now)) {
    x.move_ended = true;
    imu_yaw_stop(now);
  }
  imu_yaw_poll(now);  // nothing unless a gait's sum is running
}

uint8_t exec_move_waiting(void) { return x.move_ended ? x.move_owner : ORIGIN_NONE; }

void exec_move_reply(Reply *r) {
  reply_move(r, gait_result());
  x.move_ended = false;
  x.move_owner = ORIGIN_NONE;
}
