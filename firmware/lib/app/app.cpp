// app: the command executor shared by every line source, and the background work (gait, MOVE
// replies to the consoles, the USB console) that runs from loop() and from inside link waits.
#include "app.h"
#include "config.h"
#include "gait.h"
#include "hal.h"
#include "imu.h"
#include "link.h"
#include "servo.h"
#include "sonar.h"

#define NO_OWNER 0xFF

static Console usb, ser1;
static bool serial1_console;     // Serial1 is a line console (since reset)
static uint8_t last_err;
static uint8_t gait_owner = NO_OWNER;
static bool gait_done;           // the gait ended; its reply is not sent yet

static void ser1_write(const uint8_t *b, uint16_t n) { hal_uart_write(b, n); }

void app_init(int16_t (*usb_read)(void), void (*usb_write)(const uint8_t *, uint16_t), bool serial1_is_console) {
  console_init(&usb, ORIGIN_USB, usb_read, usb_write);
  console_init(&ser1, ORIGIN_SERIAL1, hal_uart_read, ser1_write);
  serial1_console = serial1_is_console;
  last_err = 0;
  gait_owner = NO_OWNER;
  gait_done = false;
}

uint8_t app_stored_console(void) {
  uint8_t v = hal_eeprom_read(EEPROM_CONSOLE_ADDR);
  return (v & 0xF0) == EEPROM_CONSOLE_MAGIC ? (uint8_t)(v & 1) : 0;
}

static void fill_move(Reply *r) {
  const GaitResult *g = gait_result();
  reply_move(r, g->asked, g->done, g->ms, g->stopped);
}

static uint8_t run(uint8_t origin, const Command *c, Reply *r, bool *deferred) {
  switch (c->id) {
    case CMD_US: {
      int16_t mm[SONAR_MAX_READINGS];
      uint8_t n = (uint8_t)c->arg[1];
      for (uint8_t i = 0; i < n; i++) {
        mm[i] = sonar_ping((uint8_t)c->arg[0]);
        if (mm[i] == SONAR_STUCK) return ERR_ECHO_STUCK;
      }
      reply_us(r, (uint8_t)c->arg[0], mm, n);
      return ERR_NONE;
    }
    case CMD_MOVE: {
      GaitMove m = {(int8_t)c->arg[0], (int8_t)c->arg[1], (int8_t)c->arg[2],
                    (uint8_t)c->arg[3], (uint8_t)c->arg[4], (uint8_t)c->arg[5]};
      gait_owner = origin;
      gait_done = false;
      gait_start(&m, hal_millis());
      imu_yaw_start(hal_millis());
      *deferred = true;
      return ERR_NONE;
    }
    case CMD_IMU: {
      ImuReading m = {0, 0, 0, 0, 0, 0, 0, 0};
      uint8_t e = imu_read(&m);
      if (!e) reply_imu(r, &m);
      return e;
    }
    case CMD_STATUS: {
      const LinkStats *ls = link_stats();
      StatusData s;
      s.up_ms = hal_millis();
      s.reset_flags = hal_reset_flags();
      s.ram_free = hal_free_ram();
      s.moving = gait_running();
      for (uint8_t i = 0; i < SERVO_COUNT; i++) s.servo_us[i] = servo_pos_us(i);
      s.link_up = !serial1_console && link_up();
      s.rx = ls->rx;
      s.tx = ls->tx;
      s.crc = ls->crc;
      s.retry = ls->retry;
      s.restart = ls->restart;
      s.err = last_err;
      reply_status(r, &s);
      return ERR_NONE;
    }
    case CMD_STOP: {
      bool was = gait_stop(hal_millis());
      if (was) gait_done = true;
      imu_yaw_stop(hal_millis());
      reply_stop(r, was);
      return ERR_NONE;
    }
    case CMD_SERVO: {
      uint8_t i = (uint8_t)c->arg[0];
      if (c->argc == 2) servo_set_target(i, (uint16_t)c->arg[1]);
      reply_servo(r, i, c->argc == 2 ? servo_target_us(i) : servo_pos_us(i));
      return ERR_NONE;
    }
    case CMD_CONSOLE: {
      if (c->argc == 1 && !hal_eeprom_write(EEPROM_CONSOLE_ADDR, (uint8_t)(EEPROM_CONSOLE_MAGIC | c->arg[0])))
        return ERR_EEPROM_WRITE;
      reply_console(r, app_stored_console(), serial1_console ? 1 : 0);
      return ERR_NONE;
    }
    default:
      return ERR_UNKNOWN_COMMAND;
  }
}

uint16_t app_exec(uint8_t origin, const LineBuffer *line, uint8_t state, Reply *r) {
  Command cmd = {CMD_NONE, 0, {0, 0, 0, 0, 0, 0}};
  uint8_t err = state == LINE_ERROR ? line->error : proto_parse(line->buf, line->len, &cmd);
  if (!err && gait_running() && cmd.id != CMD_STOP && cmd.id != CMD_STATUS && cmd.id != CMD_IMU) err = ERR_BUSY;
  bool deferred = false;
  if (!err) err = run(origin, &cmd, r, &deferred);
  if (err) {
    last_err = err;
    r->len = 0;  // NOTE: a reply cut short by an error is replaced, never mixed
    reply_error(r, err);
    return error_http(err);
  }
  return deferred ? EXEC_DEFERRED : 200;
}

bool app_rest_done(Reply *r) {
  if (!gait_done || gait_owner != ORIGIN_REST) return false;
  gait_done = false;
  gait_owner = NO_OWNER;
  fill_move(r);
  return true;
}

void app_background(void) {
  static bool inside;
  if (inside) return;
  inside = true;
  hal_wdt_pet();
  uint32_t now = hal_millis();
  if (gait_poll(now)) {
    gait_done = true;
    imu_yaw_stop(now);
  }
  imu_yaw_poll(now);  // nothing unless a gait's sum is running
  if (gait_done && (gait_owner == ORIGIN_USB || gait_owner == ORIGIN_SERIAL1)) {
    gait_done = false;
    console_send(gait_owner == ORIGIN_USB ? &usb : &ser1, fill_move);
    gait_owner = NO_OWNER;
  }
  console_poll(&usb, app_exec, 64);
  inside = false;
}


void app_poll_serial1(void) { console_poll(&ser1, app_exec, 64); }
