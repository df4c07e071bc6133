/* rig.h: shared state of the crawler HIL rig (one simulated Yún 32U4 and its parts).
 * NOTE: simavr is single-threaded; every function here runs on the one sim thread. */
#ifndef RIG_H
#define RIG_H

#include <stdint.h>
#include <stddef.h>
#include <sim_avr.h>
#include <sim_irq.h>
#include "config.h"                 /* the firmware's pins, counts and constants: the one source */

#define RIG_F_HZ 16000000u
#define CYCLES_PER_US (RIG_F_HZ / 1000000u)

/* --- pins.c: Arduino pin number -> port/bit (32U4 Leonardo/Yún variant) --- */
typedef struct {
	char port;          /* 'B'..'F' */
	uint8_t bit;
	avr_irq_t *irq;     /* pin IRQ of that port bit */
} rig_pin_t;

enum { LEVEL_LOW = 0, LEVEL_HIGH = 1, LEVEL_FLOAT = 2 };

int pin_from_arduino(int arduino_pin, rig_pin_t *out);   /* 0 ok, -1 no such pin */
void pin_attach(avr_t *avr, rig_pin_t *p);
int pin_level(avr_t *avr, const rig_pin_t *p);          /* LEVEL_*: output → PORT, input → pull-up or float */
int pin_is_output(avr_t *avr, const rig_pin_t *p);

/* --- clock.c: absolute simulated time and pacing --- */
uint64_t clock_cycles(void);          /* monotonic across AVR resets */
uint64_t clock_us(void);
void clock_note_reset(void);          /* call from the avr->reset hook (inside avr_reset) */
void clock_advance(uint64_t cycles);  /* time that passes while the core does not run (held in reset) */
uint64_t wall_us(void);

/* --- sonar.c: 2x CD4051 + 4x HC-SR04 --- */
typedef struct {
	int has_target;
	double range_mm;
	double sigma_mm;
	int trig;               /* level the sensor's TRIG sees */
	uint64_t trig_rise;     /* absolute cycle of the rising edge */
	int busy;
	int echo;
	uint32_t pings;
	uint32_t last_width_us;
	uint64_t echo_width_cycles;
} sonar_t;

void sonar_init(avr_t *avr);
void sonar_reset(void);               /* AVR reset: cycle timers are gone */
void sonar_update(void);              /* re-evaluate muxes after any pin change */
int sonar_cmd_range(int s, int has_target, double mm);
void sonar_set_noise(int s, double sigma_mm);
void sonar_seed(uint64_t seed);
extern sonar_t g_sonar[SONAR_COUNT];
extern uint32_t g_sonar_short, g_sonar_busy;
extern double g_echo_delay_us, g_sound_mps;
extern int g_fault_inh_float;
void sonar_mux_report(char *buf, size_t n);
void sonar_report(char *buf, size_t n);
/* the world's echoes, one consumed per ping of that sensor; an empty queue falls back to the static range */
enum { ECHO_MM, ECHO_US, ECHO_NONE };
typedef struct {
	int kind;               /* ECHO_MM: a path of value mm (each way), timed in the rig's air; ECHO_US: an echo
	                         * width of value us; ECHO_NONE: no echo (the HC-SR04's 38 ms idle pulse) */
	double value;
} echo_t;
#define ECHO_QUEUE_MAX 256
#define ECHO_WIDTH_MAX_US 60000.0
#define NO_TARGET_US 38000.0          /* the HC-SR04's echo when nothing answers */
int sonar_queue_push(int s, const echo_t *e, unsigned n);   /* all or nothing; -1: the queue would overflow */
void sonar_queue_clear(int s);
unsigned sonar_queue_len(int s);
void sonar_queue_report(char *buf, size_t n);
#define SONAR_RANGE_MAX_MM 10000.0    /* farther (or `none`): no echo, the 38 ms idle pulse */

/* --- servo.c: pulse decoders and trace ring --- */
typedef struct {
	uint8_t ch;
	uint8_t flags;          /* SERVO_F_* */
	uint16_t width_us;
	uint32_t period_us;
	uint64_t t_us;          /* rising edge */
} pulse_t;

enum { SERVO_F_UNPOWERED = 1, SERVO_F_LOW = 2, SERVO_F_HIGH = 4 };

void servo_init(avr_t *avr, size_t ring_size);
void servo_reset(void);
size_t servo_trace(uint64_t since_us, int has_since, char *buf, size_t n);
void servo_report(char *buf, size_t n);
extern int g_fault_servo_unpowered;

/* --- mpu6050.c --- */
void mpu_init(avr_t *avr);
void mpu_reset(void);
void mpu_set_raw(const int16_t v[7]);
void mpu_report(char *buf, size_t n);
int mpu_gyro_push(int16_t gz, uint32_t duration_us, int queue);  /* 0 ok, -1 queue full; queue: after the last */
void mpu_gyro_clear(void);
void mpu_gyro_report(char *buf, size_t n);
/* the part's own z-rate errors: zero-rate offset and white noise sigma per sample (1/1000 LSB), the noise's seed */
void mpu_gyro_errors(int64_t zro_mlsb, int64_t sigma_mlsb, uint64_t seed, int reseed);
void mpu_gyro_errors_report(char *buf, size_t n);
void mpu_after_run(void);             /* applies the stuck fault outside the TWI callback */
extern int g_fault_imu_absent, g_fault_imu_stuck;
extern int g_mpu_stuck_pending;      /* set by the part, cleared by mpu_after_run() */

/* --- twi_fix.c: simavr 1.6 TWI corrections (polled TWINT, SLA+W status) --- */
void twi_fix_init(avr_t *avr);
void twi_fix_reset(void);

/* --- uart.c: USART1 <-> pty --- */
int uart_init(avr_t *avr, const char *link_path);
const char *uart_pty_name(void);
int uart_fd(void);                    /* pty master, for poll() */
void uart_service(void);              /* move bytes pty <-> buffers */
void uart_reset(void);
void uart_report(char *buf, size_t n);
void uart_close(void);
int uart_wants_write(void);

/* --- ram.c: RAM paint, stack high-water mark, ELF symbols, EEPROM --- */
int ram_read_symbols(const char *elf_path);
void ram_paint(avr_t *avr);
void ram_report(avr_t *avr, char *buf, size_t n);
extern uint16_t g_heap_start;
int eeprom_load_file(avr_t *avr, const char *path, char *err, size_t n);
int eeprom_write(avr_t *avr, uint32_t addr, const uint8_t *b, size_t len);
int eeprom_read(avr_t *avr, uint32_t addr, uint8_t *b, size_t len);
int hex_decode(const char *hex, uint8_t *out, size_t max, size_t *len);
int hex_nibble(char c);
void ram_forget_symbols(void);        /* a new image without symbols: heap_start unknown */               /* 0..15, -1 for a non-hex character */

/* --- flash.c: the program flash as a bootloader sees it --- */
#define SPM_PAGE_BYTES 128u           /* ATmega32U4 flash page */
uint32_t flash_app_bytes(void);       /* below the boot section */
void flash_report(char *buf, size_t n);
int flash_load_hex(const char *path, uint32_t *data_bytes, uint32_t *end, char *err, size_t n);
void flash_erase_app(void);
int flash_program(uint32_t addr, const uint8_t *b, size_t n);   /* clears bits only, as SPM does */
int flash_read(uint32_t addr, uint8_t *b, size_t n);
void flash_set_image_name(const char *path);
uint32_t crc32_of(const uint8_t *p, size_t n);

/* --- control.c: the text control channel --- */
int control_init(const char *socket_path);  /* NULL = stdin/stdout */
void control_poll_fds(int *fds, int *n);
int control_service(void);            /* handles pending lines; returns 1 when quit */
void control_event(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
void control_send(const char *line);  /* one line to the client now (a reply that must precede an event) */
void control_close(void);
extern int g_control_eof;             /* stdin closed */

/* --- commands.c: the command table --- */
typedef struct {
	const char *command, *option, *key, *unit;   /* `sound MPS`, `--sound-mps X`, `sound_mps=` in replies */
	double *value;
	double lo, hi;
} setting_t;
extern const setting_t g_settings[];  /* set by their command or command-line option, in one range */
extern const size_t g_n_settings;
#define CONTROL_MAX_ARGS 64           /* tokens of one request line, the command's name included */
int commands_execute(int argc, char **argv, char *reply, size_t n);   /* reply line into reply; 1 on quit */

/* --- main.c --- */
extern avr_t *g_avr;
extern double g_speed_target;
extern int g_quiet;
void rig_reset_avr(void);             /* `reset`: power-on-like (PORF) */
void rig_reset_after_flash(void);     /* after a new image: reset (EXTRF), unless held in reset */
int rig_hold(void);                   /* RESET held low: -1 if it already is */
int rig_release(void);                /* RESET let go: the program starts (EXTRF); -1 if not held */
int rig_held(void);
void rig_speed_report(char *buf, size_t n);
void rig_speed_set(double x);
void rig_lease_set(uint64_t us);
void rig_lease_renew(void);
void rig_lease_report(char *buf, size_t n);
int rig_halted(void);
void rig_log(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

#endif
