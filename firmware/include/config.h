/* config.h: the crawler's hardware on one page (pins, timings, limits, calibration).
 *
 * Plain C preprocessor only: the firmware, its native tests and the twin's C rig all include it.
 * Pins are Arduino pin numbers of the Leonardo/Yun variant; CONFIG_PIN_PORT(n) / CONFIG_PIN_BIT(n)
 * give the AVR port letter ('B'..'F') and bit of a pin, so nobody keeps a second copy of the map.
 * NOTE: change a value here, never in a module; the #error checks at the end catch what cannot work.
 */
#ifndef CONFIG_H
#define CONFIG_H

#define FW_VERSION "0.1.0"

/* ---- The board (Arduino Yun: ATmega32U4 with the Caterina bootloader) ------------------------------ */
#define APP_SECTION_BYTES 28672          /* flash for the firmware; the bootloader owns 0x7000..0x7FFF */
#define FLASH_BYTES 32768                /* ATmega32U4 program flash */
#define RAM_BYTES 2560                   /* ATmega32U4 SRAM */

/* ---- Pin map (wiring table: docs/hardware.md) ----------------------------------------------- */
/* Reserved, never touched by this firmware: D0/D1 Serial1 to Linux, D2/D3 I2C (MPU-6050),
 * D7 Linux handshake, D13 LED. */
#define SONAR_TRIG_PIN 12     /* PD6 -> COM of the trigger mux */
#define SONAR_ECHO_PIN 4      /* PD4 = ICP1 <- COM of the echo mux (Timer1 input capture) */
#define MUX_SEL_A_PIN 18      /* A0 = PF7, select A of both muxes */
#define MUX_SEL_B_PIN 19      /* A1 = PF6, select B of both muxes (C tied to GND: channels 0-3) */
#define TRIG_MUX_INH_PIN 20   /* A2 = PF5, INHIBIT of the trigger mux, active high */
#define ECHO_MUX_INH_PIN 21   /* A3 = PF4, INHIBIT of the echo mux, active high */
#define SERVO0_PIN 5          /* PC6, big foot forward/back */
#define SERVO1_PIN 6          /* PD7, big foot height */
#define SERVO2_PIN 9          /* PB5, front foot */
#define SERVO3_PIN 10         /* PB6, back foot */

#define SONAR_COUNT 4         /* sensors 0 front, 1 left, 2 back, 3 right = mux channels 0-3 */
#define SERVO_COUNT 4

/* ---- Servos ---------------------------------------------------------------------------------- */
/* Pulse limits no command can exceed, centre trim (added to the mid-point, 50 %) and direction
 * (+1: 0 % = MIN_US, -1: 0 % = MAX_US), all in microseconds. */
#define SERVO0_MIN_US 1000
#define SERVO0_MAX_US 2000
#define SERVO0_TRIM_US 0
#define SERVO0_DIR 1
#define SERVO1_MIN_US 1000
#define SERVO1_MAX_US 2000
#define SERVO1_TRIM_US 0
#define SERVO1_DIR 1
#define SERVO2_MIN_US 1000
#define SERVO2_MAX_US 2000
#define SERVO2_TRIM_US 0
#define SERVO2_DIR 1
#define SERVO3_MIN_US 1000
#define SERVO3_MAX_US 2000
#define SERVO3_TRIM_US 0
#define SERVO3_DIR 1
#define SERVO_FRAME_US 20000             /* 50 Hz; the 4 pulses are sent one after another */
#define SERVO_MAX_SPEED_US_PER_FRAME 20  /* ramp: at most this change per servo per frame */
#define SERVO_ISR_LEAD_US 16             /* compare fires this early; the ISR spins to the edge */
#define SERVO_GUARD_US 40                /* ISR time between two pulses, reserved in the frame */

/* ---- Sonar (HC-SR04 behind two CD4051) ---------------------------------------------------------- */
#define SONAR_PING_GAP_MS 60             /* minimum time from one ping to the next */
#define SONAR_TRIG_US 12                 /* trigger pulse width (>= 10 us) */
#define SONAR_MUX_SETTLE_US 2            /* select/INH to trigger (CD4051B: < 1 us) */
#define SONAR_RISE_TIMEOUT_US 6000       /* trigger end to echo rise, else "no echo" */
#define SONAR_ECHO_MAX_US 30000          /* longer echo = nothing in range (HC-SR04 idles ~38 ms) */
#define SONAR_SPEED_OF_SOUND_MM_S 343000UL /* at 20 degC; distance = width * c / 2 */
#define SONAR_MAX_READINGS 32            /* readings per US request */

/* ---- IMU (MPU-6050 on TWI) ------------------------------------------------------------------------ */
#define IMU_ADDR 0x68                    /* 7-bit; AD0 low */
#define IMU_TWI_HZ 100000UL
#define IMU_TWI_TIMEOUT_US 2000          /* per bus step (start, address, byte, stop) */
#define IMU_YAW_PERIOD_MS 10             /* z rate read this often while a gait runs (the turn's sum) */
#define IMU_YAW_SETTLE_MS 300            /* ... and for this long after it ended (the body settles) */

/* ---- Link (Yun Bridge on Serial1) ----------------------------------------------------------------- */
#define BRIDGE_BAUD 250000UL
#define BRIDGE_PORT 5555                 /* the LuCI controller connects here */
#define BRIDGE_REPLY_TIMEOUT_MS 200      /* wait for a reply's start byte */
#define BRIDGE_BYTE_TIMEOUT_MS 10        /* wait for each later byte of a reply */
#define BRIDGE_RETRY_DELAY_MS 100        /* after a failed attempt, before the retransmit */
#define BRIDGE_MAX_RETRIES 20            /* then the link is started again */
#define BRIDGE_BEGIN_RETRIES 5           /* XX100 attempts per start-up round */
#define BRIDGE_SILENCE_MS 1000           /* quiet line wanted before start-up */
#define BRIDGE_SILENCE_ROUNDS 5          /* then give up this start-up (chatter without end) */
#define BRIDGE_RESTART_BACKOFF_MS 2000   /* after a failed start-up or a refused listen, before the next */
#define BRIDGE_SHELL_WAIT_MS 250         /* after the Ctrl-C and after the first LF to the shell */
#define BRIDGE_RUN_WAIT_MS 500           /* after the second LF and after run-bridge */
#define BRIDGE_POLL_MS 20                /* accept/read poll period while idle */
#define BRIDGE_CLIENT_TIMEOUT_MS 3000    /* a REST client must send its line within this */
#define BRIDGE_KEEPALIVE_MS 1000         /* a space to the REST client while a MOVE runs */
#define BRIDGE_RX_MAX 64                 /* largest reply payload accepted */

/* ---- USB console (CDC-ACM) ----------------------------------------------------------------------- */
#define USB_TX_TIMEOUT_MS 250            /* a host that opened the port but does not read: then drop */
#define USB_TOUCH_BAUD 1200              /* line coding that, with DTR dropped, resets into the bootloader */

/* ---- Protocol, console, system -------------------------------------------------------------------- */
#define LINE_MAX 63                      /* bytes of one command line, without its terminator */
#define MOVE_FOOT_MAX 100                /* MOVE's three feet: -MOVE_FOOT_MAX..MOVE_FOOT_MAX (% around the 50 % rest) */
#define MOVE_HEIGHT_MAX 100              /* MOVE's MinHeight and MaxHeight: 0..MOVE_HEIGHT_MAX % */
#define MOVE_MAX_COUNT 20                /* AmountMovements 1..MOVE_MAX_COUNT */
#define WATCHDOG_TIMEOUT_MS 1000         /* period: a hang is noted after one, reset after two */
#define EEPROM_CONSOLE_ADDR 0            /* one byte: magic in the high nibble, mode in bit 0 */

/* ---- Pin helpers (Leonardo/Yun variant) ----------------------------------------------------------- */
#define CONFIG_PIN_PORT(n) \
  ((n) == 0 || (n) == 1 || (n) == 2 || (n) == 3 || (n) == 4 || (n) == 6 || (n) == 12 ? 'D' : \
   (n) == 5 || (n) == 13 ? 'C' : (n) == 7 ? 'E' : \
   (n) == 8 || (n) == 9 || (n) == 10 || (n) == 11 ? 'B' : \
   (n) >= 18 && (n) <= 23 ? 'F' : '?')
#define CONFIG_PIN_BIT(n) \
  ((n) == 0 ? 2 : (n) == 1 ? 3 : (n) == 2 ? 1 : (n) == 3 ? 0 : (n) == 4 ? 4 : (n) == 5 ? 6 : \
   (n) == 6 ? 7 : (n) == 7 ? 6 : (n) == 8 ? 4 : (n) == 9 ? 5 : (n) == 10 ? 6 : (n) == 11 ? 7 : \
   (n) == 12 ? 6 : (n) == 13 ? 7 : (n) == 18 ? 7 : (n) == 19 ? 6 : (n) == 20 ? 5 : (n) == 21 ? 4 : \
   (n) == 22 ? 1 : (n) == 23 ? 0 : -1)
#define CONFIG_PIN_RESERVED(n) ((n) == 0 || (n) == 1 || (n) == 2 || (n) == 3 || (n) == 7 || (n) == 13)

/* ---- Checks ----------------------------------------------------------------------------------- */
#if CONFIG_PIN_PORT(SONAR_TRIG_PIN) == '?' || CONFIG_PIN_PORT(MUX_SEL_A_PIN) == '?' || \
    CONFIG_PIN_PORT(MUX_SEL_B_PIN) == '?' || CONFIG_PIN_PORT(TRIG_MUX_INH_PIN) == '?' || \
    CONFIG_PIN_PORT(ECHO_MUX_INH_PIN) == '?' || CONFIG_PIN_PORT(SERVO0_PIN) == '?' || \
    CONFIG_PIN_PORT(SERVO1_PIN) == '?' || CONFIG_PIN_PORT(SERVO2_PIN) == '?' || \
    CONFIG_PIN_PORT(SERVO3_PIN) == '?'
#error "config.h: a pin is not a digital pin of the Leonardo/Yun map (D0-D13, A0-A5 = 18-23)"
#endif
#if CONFIG_PIN_RESERVED(SONAR_TRIG_PIN) || CONFIG_PIN_RESERVED(SONAR_ECHO_PIN) || \
    CONFIG_PIN_RESERVED(MUX_SEL_A_PIN) || CONFIG_PIN_RESERVED(MUX_SEL_B_PIN) || \
    CONFIG_PIN_RESERVED(TRIG_MUX_INH_PIN) || CONFIG_PIN_RESERVED(ECHO_MUX_INH_PIN) || \
    CONFIG_PIN_RESERVED(SERVO0_PIN) || CONFIG_PIN_RESERVED(SERVO1_PIN) || \
    CONFIG_PIN_RESERVED(SERVO2_PIN) || CONFIG_PIN_RESERVED(SERVO3_PIN)
#error "config.h: a pin collides with a reserved pin (D0/D1 Serial1, D2/D3 I2C, D7 handshake, D13 LED)"
#endif
#if SONAR_ECHO_PIN != 4
#error "config.h: the echo is timed by Timer1 input capture, which exists only on D4 (ICP1)"
#endif
#define CONFIG_PIN_ID(n) (CONFIG_PIN_PORT(n) * 8 + CONFIG_PIN_BIT(n))
#if CONFIG_PIN_ID(SERVO0_PIN) == CONFIG_PIN_ID(SERVO1_PIN) || CONFIG_PIN_ID(SERVO0_PIN) == CONFIG_PIN_ID(SERVO2_PIN) || \
    CONFIG_PIN_ID(SERVO0_PIN) == CONFIG_PIN_ID(SERVO3_PIN) || CONFIG_PIN_ID(SERVO1_PIN) == CONFIG_PIN_ID(SERVO2_PIN) || \
    CONFIG_PIN_ID(SERVO1_PIN) == CONFIG_PIN_ID(SERVO3_PIN) || CONFIG_PIN_ID(SERVO2_PIN) == CONFIG_PIN_ID(SERVO3_PIN)
#error "config.h: two servos share a pin"
#endif
#if CONFIG_PIN_ID(MUX_SEL_A_PIN) == CONFIG_PIN_ID(MUX_SEL_B_PIN) || \
    CONFIG_PIN_ID(TRIG_MUX_INH_PIN) == CONFIG_PIN_ID(ECHO_MUX_INH_PIN) || \
    CONFIG_PIN_ID(SONAR_TRIG_PIN) == CONFIG_PIN_ID(SONAR_ECHO_PIN)
#error "config.h: two sonar/mux signals share a pin"
#endif
#if SERVO0_MIN_US >= SERVO0_MAX_US || SERVO1_MIN_US >= SERVO1_MAX_US || \
    SERVO2_MIN_US >= SERVO2_MAX_US || SERVO3_MIN_US >= SERVO3_MAX_US
#error "config.h: a servo's MIN_US must be below its MAX_US"
#endif
#if SERVO0_MIN_US < 500 || SERVO1_MIN_US < 500 || SERVO2_MIN_US < 500 || SERVO3_MIN_US < 500 || \
    SERVO0_MAX_US > 2500 || SERVO1_MAX_US > 2500 || SERVO2_MAX_US > 2500 || SERVO3_MAX_US > 2500
#error "config.h: servo pulses must stay within 500-2500 us"
#endif
#if (SERVO0_DIR != 1 && SERVO0_DIR != -1) || (SERVO1_DIR != 1 && SERVO1_DIR != -1) || \
    (SERVO2_DIR != 1 && SERVO2_DIR != -1) || (SERVO3_DIR != 1 && SERVO3_DIR != -1)
#error "config.h: a servo direction is +1 or -1"
#endif
#if (SERVO0_MIN_US + SERVO0_MAX_US) / 2 + SERVO0_TRIM_US <= SERVO0_MIN_US || \
    (SERVO0_MIN_US + SERVO0_MAX_US) / 2 + SERVO0_TRIM_US >= SERVO0_MAX_US || \
    (SERVO1_MIN_US + SERVO1_MAX_US) / 2 + SERVO1_TRIM_US <= SERVO1_MIN_US || \
    (SERVO1_MIN_US + SERVO1_MAX_US) / 2 + SERVO1_TRIM_US >= SERVO1_MAX_US || \
    (SERVO2_MIN_US + SERVO2_MAX_US) / 2 + SERVO2_TRIM_US <= SERVO2_MIN_US || \
    (SERVO2_MIN_US + SERVO2_MAX_US) / 2 + SERVO2_TRIM_US >= SERVO2_MAX_US || \
    (SERVO3_MIN_US + SERVO3_MAX_US) / 2 + SERVO3_TRIM_US <= SERVO3_MIN_US || \
    (SERVO3_MIN_US + SERVO3_MAX_US) / 2 + SERVO3_TRIM_US >= SERVO3_MAX_US
#error "config.h: a servo's trimmed centre must lie inside its MIN_US..MAX_US"
#endif
#if SERVO_FRAME_US < 4 * (2500 + SERVO_GUARD_US) + 2000 || SERVO_FRAME_US > 30000
#error "config.h: SERVO_FRAME_US must hold 4 full pulses plus slack and fit Timer1 (<= 30000 us)"
#endif
#if SERVO_MAX_SPEED_US_PER_FRAME < 1 || SERVO_MAX_SPEED_US_PER_FRAME > 200
#error "config.h: SERVO_MAX_SPEED_US_PER_FRAME must be 1-200"
#endif
#if SERVO_ISR_LEAD_US < 4 || SERVO_ISR_LEAD_US >= SERVO_GUARD_US
#error "config.h: SERVO_ISR_LEAD_US must be 4 us or more and below SERVO_GUARD_US"
#endif
#if SONAR_TRIG_US < 10 || SONAR_TRIG_US > 100
#error "config.h: the HC-SR04 needs a trigger of 10-100 us"
#endif
#if SONAR_ECHO_MAX_US > 32000 || SONAR_ECHO_MAX_US < 1000
#error "config.h: SONAR_ECHO_MAX_US must be 1000-32000 (Timer1 wraps every 32768 us)"
#endif
#if SONAR_PING_GAP_MS * 1000L < SONAR_ECHO_MAX_US
#error "config.h: SONAR_PING_GAP_MS must exceed the longest echo"
#endif
#if SONAR_MAX_READINGS < 1 || SONAR_MAX_READINGS > 32
#error "config.h: SONAR_MAX_READINGS must be 1-32"
#endif
#if LINE_MAX < 32 || LINE_MAX > 120
#error "config.h: LINE_MAX must be 32-120"
#endif
#if BRIDGE_RX_MAX < 8 || BRIDGE_RX_MAX > 250
#error "config.h: BRIDGE_RX_MAX must be 8-250"
#endif
#if BRIDGE_SHELL_WAIT_MS % 10 || BRIDGE_RUN_WAIT_MS % 10 || BRIDGE_SHELL_WAIT_MS > 1270 || BRIDGE_RUN_WAIT_MS > 1270
#error "config.h: the start-up waits are kept in 10 ms steps, at most 1270 ms"
#endif
#if BRIDGE_MAX_RETRIES < 1 || BRIDGE_BEGIN_RETRIES < 1
#error "config.h: the link needs at least one attempt"
#endif
#if BRIDGE_REPLY_TIMEOUT_MS + BRIDGE_RETRY_DELAY_MS + 8 * BRIDGE_BYTE_TIMEOUT_MS >= WATCHDOG_TIMEOUT_MS
#error "config.h: one link attempt must finish well within the watchdog timeout"
#endif
#if WATCHDOG_TIMEOUT_MS != 15 && WATCHDOG_TIMEOUT_MS != 30 && WATCHDOG_TIMEOUT_MS != 60 && \
    WATCHDOG_TIMEOUT_MS != 120 && WATCHDOG_TIMEOUT_MS != 250 && WATCHDOG_TIMEOUT_MS != 500 && \
    WATCHDOG_TIMEOUT_MS != 1000 && WATCHDOG_TIMEOUT_MS != 2000 && WATCHDOG_TIMEOUT_MS != 4000 && \
    WATCHDOG_TIMEOUT_MS != 8000
#error "config.h: WATCHDOG_TIMEOUT_MS must be one of the AVR watchdog periods"
#endif
#if WATCHDOG_TIMEOUT_MS < 500
#error "config.h: a sonar request with its waits needs a watchdog of at least 500 ms"
#endif
#if MOVE_MAX_COUNT < 1 || MOVE_MAX_COUNT > 100
#error "config.h: MOVE_MAX_COUNT must be 1-100"
#endif
#if MOVE_FOOT_MAX < 1 || MOVE_FOOT_MAX > 100 || MOVE_HEIGHT_MAX < 1 || MOVE_HEIGHT_MAX > 100
#error "config.h: MOVE_FOOT_MAX and MOVE_HEIGHT_MAX must be 1-100 (the gait maps them onto 0..100 %)"
#endif

#endif /* CONFIG_H */
