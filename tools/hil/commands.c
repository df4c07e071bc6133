/* commands.c: every control-channel command (docs/rig.md, "Commands") as one table of {name, argument counts,
 * handler, usage, report}. The dispatcher checks the argument count against the table and answers a bare name
 * with the command's report; `help` and the unknown-command reply are generated from it. A handler writes its
 * one reply line into `out`. */
#include "rig.h"
#include <errno.h>
#include <stdarg.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
	char *buf;
	size_t n;
	const char *usage;         /* of the command being run, for its own finer syntax errors */
} out_t;

typedef enum { RUN_ON, RUN_QUIT } run_t;
typedef run_t (*handler_t)(int argc, char **argv, out_t *o);

typedef void (*report_t)(char *buf, size_t n);

typedef struct {
	const char *name;
	int min_args, max_args;     /* after the name */
	handler_t run;              /* with arguments (NULL: the command takes none) */
	const char *usage;
	report_t report;            /* the reply to the bare name (NULL: run handles it too) */
} command_t;

static run_t reply(out_t *o, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static run_t reply(out_t *o, const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(o->buf, o->n, fmt, ap);
	va_end(ap);
	return RUN_ON;
}

static run_t syntax(out_t *o)
{
	return reply(o, "err syntax usage: %s", o->usage);
}

/* for commands whose reply must go before what they set off (a reset's event) */
static void reply_now(out_t *o, const char *text)
{
	control_send(text);
	o->buf[0] = 0;
}

static run_t range(out_t *o, const char *what)
{
	return reply(o, "err range %s", what);
}

static run_t state(out_t *o, const char *what)
{
	return reply(o, "err state %s", what);
}

/* ---- parsing helpers: the whole token must be consumed ---- */
static int p_long(const char *s, long long lo, long long hi, long long *v)
{
	char *e;
	errno = 0;
	long long x = strtoll(s, &e, 0);
	if (errno || e == s || *e || x < lo || x > hi)
		return -1;
	*v = x;
	return 0;
}

static int p_u64(const char *s, uint64_t *v)
{
	char *e;
	errno = 0;
	if (*s == '-')
		return -1;
	unsigned long long x = strtoull(s, &e, 0);
	if (errno || e == s || *e)
		return -1;
	*v = x;
	return 0;
}

static int p_double(const char *s, double lo, double hi, double *v)
{
	char *e;
	errno = 0;
	double x = strtod(s, &e);
	if (errno || e == s || *e || !isfinite(x) || x < lo || x > hi)
		return -1;
	*v = x;
	return 0;
}

/* a reply of bytes (eeprom, flash_read): the printf-formatted head, then the bytes as hex digits (as far as the
 * reply has room) */
static run_t reply_hex(out_t *o, const uint8_t *b, size_t n, const char *fmt, ...)
	__attribute__((format(printf, 4, 5)));
static run_t reply_hex(out_t *o, const uint8_t *b, size_t n, const char *fmt, ...)
{
	static const char hx[] = "0123456789abcdef";
	va_list ap;
	va_start(ap, fmt);
	int head = vsnprintf(o->buf, o->n, fmt, ap);
	va_end(ap);
	size_t k = head < 0 ? 0 : (size_t)head < o->n ? (size_t)head : o->n - 1;
	for (size_t i = 0; i < n && k + 3 < o->n; i++) {
		o->buf[k++] = hx[b[i] >> 4];
		o->buf[k++] = hx[b[i] & 15];
	}
	o->buf[k] = 0;
	return RUN_ON;
}

/* the arguments of a write (eeprom_write, flash_write): an address 0..last, then 1..max bytes as hex digits;
 * 0, or -1 with the range error written into o */
static int p_write(char **argv, long long last, const char *where, uint8_t *b, size_t max, long long *a, size_t *l,
		out_t *o)
{
	if (p_long(argv[1], 0, last, a)) {
		range(o, where);
		return -1;
	}
	if (hex_decode(argv[2], b, max, l)) {
		range(o, "hex: 1..128 bytes, even digit count");
		return -1;
	}
	return 0;
}

static int p_sensor(const char *s, long long *v)
{
	return p_long(s, 0, SONAR_COUNT - 1, v);
}

/* ---- time and pacing ---- */
static run_t c_ping(int argc, char **argv, out_t *o)
{
	(void)argc; (void)argv;
	return reply(o, "ok pong");
}

static run_t c_time(int argc, char **argv, out_t *o)
{
	(void)argc; (void)argv;
	return reply(o, "ok t_us=%llu cycle=%llu", (unsigned long long)clock_us(), (unsigned long long)clock_cycles());
}

static run_t c_speed(int argc, char **argv, out_t *o)
{
	(void)argc;
	double x;
	if (p_double(argv[1], 0, 1000, &x))
		return range(o, "speed 0..1000 (0 = free-running)");
	rig_speed_set(x);
	return reply(o, "ok target=%g", x);
}

static run_t c_lease(int argc, char **argv, out_t *o)
{
	(void)argc;
	uint64_t us;
	if (p_u64(argv[1], &us) || us > 10000000u)
		return range(o, "lease 0..10000000 us (0 = none)");
	rig_lease_set(us);
	return reply(o, "ok lease_us=%llu", (unsigned long long)us);
}

/* ---- sonars ---- */
static int parse_range_tok(const char *t, int *has, double *mm)
{
	if (strcmp(t, "none") == 0) {
		*has = 0;
		*mm = 0;
		return 0;
	}
	*has = 1;
	return p_double(t, 0, SONAR_RANGE_MAX_MM, mm);
}

static size_t fmt_ranges(char *b, size_t n)
{
	size_t k = 0;
	for (int s = 0; s < SONAR_COUNT && k < n; s++) {
		const char *sep = s ? "," : "";
		if (g_sonar[s].has_target)
			k += (size_t)snprintf(b + k, n - k, "%s%g", sep, g_sonar[s].range_mm);
		else
			k += (size_t)snprintf(b + k, n - k, "%snone", sep);
	}
	return k;
}

static run_t c_range(int argc, char **argv, out_t *o)
{
	(void)argc;
	long long s;
	int has;
	double mm;
	if (p_sensor(argv[1], &s))
		return range(o, "sensor 0..3");
	if (parse_range_tok(argv[2], &has, &mm))
		return range(o, "distance 0..10000 mm or none");
	sonar_cmd_range((int)s, has, mm);
	if (has)
		return reply(o, "ok range %lld=%g", s, mm);
	return reply(o, "ok range %lld=none", s);
}

static void ranges_report(char *buf, size_t n)
{
	size_t k = (size_t)snprintf(buf, n, "ok ranges ");
	k += fmt_ranges(buf + k, n - k);
	k += (size_t)snprintf(buf + k, n - k, " noise=");
	for (int s = 0; s < SONAR_COUNT; s++)
		k += (size_t)snprintf(buf + k, n - k, "%s%g", s ? "," : "", g_sonar[s].sigma_mm);
}

static run_t c_ranges(int argc, char **argv, out_t *o)
{
	char b[256];
	if (argc != 1 + SONAR_COUNT)
		return syntax(o);
	int has[SONAR_COUNT];
	double mm[SONAR_COUNT];
	for (int s = 0; s < SONAR_COUNT; s++)
		if (parse_range_tok(argv[1 + s], &has[s], &mm[s]))
			return range(o, "distance 0..10000 mm or none");
	for (int s = 0; s < SONAR_COUNT; s++)
		sonar_cmd_range(s, has[s], mm[s]);
	fmt_ranges(b, sizeof b);
	return reply(o, "ok ranges %s", b);
}

static int parse_echo_tok(const char *t, echo_t *e)
{
	size_t l = strlen(t);
	if (!strcmp(t, "none")) {
		*e = (echo_t){ECHO_NONE, 0};
		return 0;
	}
	if (l > 2 && !strcmp(t + l - 2, "us")) {
		char num[32];
		if (l - 2 >= sizeof num)
			return -1;
		memcpy(num, t, l - 2);
		num[l - 2] = 0;
		e->kind = ECHO_US;
		return p_double(num, 1, ECHO_WIDTH_MAX_US, &e->value) || !(e->value > 0);
	}
	e->kind = ECHO_MM;
	return p_double(t, 0, SONAR_RANGE_MAX_MM, &e->value);
}

static run_t c_echoes(int argc, char **argv, out_t *o)
{
	long long s = 0;
	int all = !strcmp(argv[1], "all");
	if (!all && p_sensor(argv[1], &s))
		return range(o, "sensor 0..3 (or all, for clear)");
	if (argc == 2)
		return syntax(o);
	if (argc == 3 && !strcmp(argv[2], "clear")) {
		for (int i = 0; i < SONAR_COUNT; i++)
			if (all || i == s)
				sonar_queue_clear(i);
		return reply(o, "ok echoes %s clear", argv[1]);
	}
	if (all)
		return range(o, "echoes are queued for one sensor at a time");
	echo_t e[CONTROL_MAX_ARGS];
	unsigned n = 0;
	for (int i = 2; i < argc; i++)
		if (parse_echo_tok(argv[i], &e[n++]))
			return reply(o, "err range echo '%.24s': MM (0..10000), WIDTHus (1..60000) or none", argv[i]);
	if (sonar_queue_push((int)s, e, n))
		return reply(o, "err range echo queue of sensor %lld full (%u of %u queued)", s, sonar_queue_len((int)s),
				ECHO_QUEUE_MAX);
	return reply(o, "ok echoes %lld queued=%u", s, sonar_queue_len((int)s));
}

static run_t c_noise(int argc, char **argv, out_t *o)
{
	(void)argc;
	long long s = 0;
	double sg;
	int all = !strcmp(argv[1], "all");
	if (!all && p_sensor(argv[1], &s))
		return range(o, "sensor 0..3 or all");
	if (p_double(argv[2], 0, 1000, &sg))
		return range(o, "sigma 0..1000 mm");
	for (int i = 0; i < SONAR_COUNT; i++)
		if (all || i == s)
			sonar_set_noise(i, sg);
	if (all)
		return reply(o, "ok noise all=%g", sg);
	return reply(o, "ok noise %lld=%g", s, sg);
}

static run_t c_seed(int argc, char **argv, out_t *o)
{
	(void)argc;
	uint64_t v;
	if (p_u64(argv[1], &v))
		return range(o, "seed: unsigned 64-bit integer");
	sonar_seed(v);
	return reply(o, "ok seed=%llu", (unsigned long long)v);
}

/* the rig's numeric settings: one row each for the command, the command-line option and their range */
const setting_t g_settings[] = {
	{"echo_delay", "--echo-delay-us", "echo_delay_us", "us", &g_echo_delay_us, 0, 30000},
	{"sound", "--sound-mps", "sound_mps", "m/s", &g_sound_mps, 100, 1000},
};
const size_t g_n_settings = sizeof g_settings / sizeof g_settings[0];

static run_t c_setting(int argc, char **argv, out_t *o)
{
	(void)argc;
	const setting_t *st = g_settings;
	while (strcmp(st->command, argv[0]))
		st++;
	double v;
	if (p_double(argv[1], st->lo, st->hi, &v))
		return reply(o, "err range %s %g..%g %s", st->command, st->lo, st->hi, st->unit);
	*st->value = v;
	return reply(o, "ok %s=%g", st->key, v);
}

/* ---- IMU ---- */
static run_t c_imu(int argc, char **argv, out_t *o)
{
	if (argc != 8)
		return syntax(o);
	int16_t v[7];
	for (int i = 0; i < 7; i++) {
		long long x;
		if (p_long(argv[1 + i], -32768, 32767, &x))
			return range(o, "imu values -32768..32767");
		v[i] = (int16_t)x;
	}
	mpu_set_raw(v);
	return reply(o, "ok imu");
}

static run_t c_gyro(int argc, char **argv, out_t *o)
{
	if (argc == 2) {
		if (strcmp(argv[1], "clear"))
			return syntax(o);
		mpu_gyro_clear();
		return reply(o, "ok gyro clear");
	}
	if (argc == 4 && strcmp(argv[3], "queue"))
		return syntax(o);
	long long gz, us;
	if (p_long(argv[1], -32768, 32767, &gz))
		return range(o, "gyro rate -32768..32767");
	if (p_long(argv[2], 1, 10000000, &us))
		return range(o, "gyro duration 1..10000000 us");
	if (mpu_gyro_push((int16_t)gz, (uint32_t)us, argc == 4))
		return range(o, "gyro queue full (64 segments playing)");
	mpu_gyro_report(o->buf, o->n);
	return RUN_ON;
}

static run_t c_gyro_errors(int argc, char **argv, out_t *o)
{
	long long zro, sigma;
	uint64_t seed = 0;
	if (argc < 3)
		return syntax(o);
	if (p_long(argv[1], -32768000LL, 32767000LL, &zro))
		return range(o, "gyro_errors zro -32768000..32767000 mLSB");
	if (p_long(argv[2], 0, 32767000LL, &sigma))
		return range(o, "gyro_errors sigma 0..32767000 mLSB");
	if (argc == 4 && p_u64(argv[3], &seed))
		return range(o, "gyro_errors seed 0..2^64-1");
	mpu_gyro_errors(zro, sigma, seed, argc == 4);
	mpu_gyro_errors_report(o->buf, o->n);
	return RUN_ON;
}

/* ---- faults ---- */
static const struct {
	const char *name;
	int *on;
} faults[] = {
	{"inh_float", &g_fault_inh_float}, {"servo_unpowered", &g_fault_servo_unpowered},
	{"imu_absent", &g_fault_imu_absent}, {"imu_stuck", &g_fault_imu_stuck},
};
#define N_FAULTS (sizeof faults / sizeof faults[0])

static void fault_report(char *buf, size_t n)
{
	size_t k = (size_t)snprintf(buf, n, "ok fault");
	for (size_t i = 0; i < N_FAULTS; i++)
		k += (size_t)snprintf(buf + k, n - k, " %s=%s", faults[i].name, *faults[i].on ? "on" : "off");
}

static run_t c_fault(int argc, char **argv, out_t *o)
{
	if (argc != 3)
		return syntax(o);
	size_t i = 0;
	while (i < N_FAULTS && strcmp(argv[1], faults[i].name))
		i++;
	if (i == N_FAULTS) {
		char names[128];
		size_t m = 0;
		for (size_t j = 0; j < N_FAULTS; j++)
			m += (size_t)snprintf(names + m, sizeof names - m, "%s%s", j ? "|" : "", faults[j].name);
		return reply(o, "err range fault %s", names);
	}
	if (strcmp(argv[2], "on") && strcmp(argv[2], "off"))
		return range(o, "fault state on|off");
	*faults[i].on = !strcmp(argv[2], "on");
	sonar_update();      /* inh_float acts on the mux at once */
	return reply(o, "ok fault %s=%s", argv[1], argv[2]);
}

/* ---- servos, stack, EEPROM, core ---- */
static run_t c_servo(int argc, char **argv, out_t *o)
{
	if (strcmp(argv[1], "trace") || (argc == 3) || (argc == 4 && strcmp(argv[2], "since")))
		return syntax(o);
	rig_lease_renew();   /* a poll of the servo trace is the world keeping up: the lease runs on from now */
	if (argc == 2) {
		servo_trace(0, 0, o->buf, o->n);
		return RUN_ON;
	}
	uint64_t t;
	if (p_u64(argv[3], &t))
		return range(o, "since: time in us");
	servo_trace(t, 1, o->buf, o->n);
	return RUN_ON;
}

static run_t c_eeprom(int argc, char **argv, out_t *o)
{
	long long a, l = 1;
	uint8_t b[128];
	if (p_long(argv[1], 0, g_avr->e2end, &a))
		return range(o, "address 0..e2end");
	if (argc == 3 && p_long(argv[2], 1, 128, &l))
		return range(o, "length 1..128");
	if (eeprom_read(g_avr, (uint32_t)a, b, (size_t)l))
		return range(o, "beyond the EEPROM");
	return reply_hex(o, b, (size_t)l, "ok eeprom addr=0x%03llx ", a);
}

static run_t c_eeprom_write(int argc, char **argv, out_t *o)
{
	(void)argc;
	long long a;
	uint8_t b[128];
	size_t l;
	if (p_write(argv, g_avr->e2end, "address 0..e2end", b, sizeof b, &a, &l, o))
		return RUN_ON;
	if (eeprom_write(g_avr, (uint32_t)a, b, l))
		return range(o, "beyond the EEPROM");
	return reply(o, "ok eeprom_write addr=0x%03llx n=%zu", a, l);
}

static run_t c_reset(int argc, char **argv, out_t *o)
{
	(void)argc; (void)argv;
	if (rig_held())
		return state(o, "the AVR is held in reset: release it");
	reply_now(o, "ok reset");       /* the reply goes before the reset's event */
	rig_reset_avr();
	return RUN_ON;
}

static run_t c_cpu(int argc, char **argv, out_t *o)
{
	(void)argc; (void)argv;
	static const char *st[] = {"limbo", "stopped", "running", "sleeping", "step", "step_done", "done", "crashed"};
	unsigned sp = g_avr->data[0x5D] | (g_avr->data[0x5E] << 8);
	int k = g_avr->state;
	return reply(o, "ok cpu pc=0x%05x sp=0x%04x sreg=0x%02x state=%s halted=%d held=%d", g_avr->pc, sp,
			g_avr->data[0x5F], k >= 0 && k < 8 ? st[k] : "?", rig_halted(), rig_held());
}

/* ---- flash and the RESET line: what a bootloader session needs ---- */
static run_t c_flash_load(int argc, char **argv, out_t *o)
{
	(void)argc;
	uint32_t bytes, end;
	char err[400];
	if (flash_load_hex(argv[1], &bytes, &end, err, sizeof err))
		return reply(o, "err %s", err);
	ram_forget_symbols();           /* an Intel HEX image has no symbols: the stack report estimates */
	uint32_t app = flash_app_bytes();
	reply(o, "ok flash_load bytes=%u end=0x%04x crc32=0x%08x held=%d", bytes, end, crc32_of(g_avr->flash, app),
			rig_held());
	reply_now(o, o->buf);
	rig_reset_after_flash();
	return RUN_ON;
}

static run_t c_flash_read(int argc, char **argv, out_t *o)
{
	(void)argc;
	long long a, l;
	static uint8_t b[64 * 1024];
	long long size = (long long)g_avr->flashend + 1;
	if (p_long(argv[1], 0, size - 1, &a))
		return range(o, "address 0..flashend");
	if (p_long(argv[2], 1, size, &l) || a + l > size)
		return range(o, "length 1..32768, within the flash");
	flash_read((uint32_t)a, b, (size_t)l);
	return reply_hex(o, b, (size_t)l, "ok flash_read addr=0x%04llx n=%lld ", a, l);
}

static run_t c_flash_write(int argc, char **argv, out_t *o)
{
	(void)argc;
	long long a;
	uint8_t b[128];
	size_t l;
	if (!rig_held())
		return state(o, "flash_write needs the AVR held in reset (hold), as a bootloader has it");
	if (p_write(argv, (long long)flash_app_bytes() - 1, "address within the application section", b, sizeof b, &a,
			&l, o))
		return RUN_ON;
	if (flash_program((uint32_t)a, b, l))
		return range(o, "data beyond the application section");
	return reply(o, "ok flash_write addr=0x%04llx n=%zu", a, l);
}

static run_t c_flash_erase(int argc, char **argv, out_t *o)
{
	(void)argc; (void)argv;
	if (!rig_held())
		return state(o, "flash_erase needs the AVR held in reset (hold), as a bootloader has it");
	flash_erase_app();
	ram_forget_symbols();
	return reply(o, "ok flash_erase bytes=%u", flash_app_bytes());
}

static run_t c_hold(int argc, char **argv, out_t *o)
{
	(void)argc; (void)argv;
	if (rig_held())
		return state(o, "already held in reset");
	reply_now(o, "ok hold");
	rig_hold();
	return RUN_ON;
}

static run_t c_release(int argc, char **argv, out_t *o)
{
	(void)argc; (void)argv;
	if (!rig_held())
		return state(o, "not held in reset");
	reply_now(o, "ok release");
	rig_release();
	return RUN_ON;
}

static run_t c_quit(int argc, char **argv, out_t *o)
{
	(void)argc; (void)argv;
	reply(o, "ok bye");
	return RUN_QUIT;
}

static run_t c_help(int argc, char **argv, out_t *o);
static void help_report(char *buf, size_t n);

static void stack_report(char *buf, size_t n)
{
	ram_report(g_avr, buf, n);
}

static const command_t commands[] = {
	{"ping", 0, 0, c_ping, "ping", NULL},
	{"time", 0, 0, c_time, "time", NULL},
	{"speed", 0, 1, c_speed, "speed [X]", rig_speed_report},
	{"lease", 0, 1, c_lease, "lease [US]", rig_lease_report},
	{"range", 2, 2, c_range, "range S MM|none", NULL},
	{"ranges", 0, SONAR_COUNT, c_ranges, "ranges [A B C D] (each MM or none)", ranges_report},
	{"echoes", 0, CONTROL_MAX_ARGS - 1, c_echoes, "echoes [S MM|WIDTHus|none ... | S|all clear]", sonar_queue_report},
	{"noise", 2, 2, c_noise, "noise S|all SIGMA_MM", NULL},
	{"seed", 1, 1, c_seed, "seed N", NULL},
	{"echo_delay", 1, 1, c_setting, "echo_delay US", NULL},
	{"sound", 1, 1, c_setting, "sound MPS", NULL},
	{"sonar", 0, 0, NULL, "sonar", sonar_report},
	{"mux", 0, 0, NULL, "mux", sonar_mux_report},
	{"imu", 0, 7, c_imu, "imu [AX AY AZ GX GY GZ TEMP]", mpu_report},
	{"gyro", 0, 3, c_gyro, "gyro [GZ US [queue] | clear]", mpu_gyro_report},
	{"gyro_errors", 0, 3, c_gyro_errors, "gyro_errors [ZRO_MLSB SIGMA_MLSB [SEED]]", mpu_gyro_errors_report},
	{"fault", 0, 2, c_fault, "fault [NAME on|off]", fault_report},
	{"servo", 0, 3, c_servo, "servo [trace [since T]]", servo_report},
	{"stack", 0, 0, NULL, "stack", stack_report},
	{"eeprom", 1, 2, c_eeprom, "eeprom ADDR [LEN]", NULL},
	{"eeprom_write", 2, 2, c_eeprom_write, "eeprom_write ADDR HEX", NULL},
	{"flash", 0, 0, NULL, "flash", flash_report},
	{"flash_load", 1, 1, c_flash_load, "flash_load FILE.hex", NULL},
	{"flash_read", 2, 2, c_flash_read, "flash_read ADDR LEN", NULL},
	{"flash_write", 2, 2, c_flash_write, "flash_write ADDR HEX", NULL},
	{"flash_erase", 0, 0, c_flash_erase, "flash_erase", NULL},
	{"hold", 0, 0, c_hold, "hold", NULL},
	{"release", 0, 0, c_release, "release", NULL},
	{"reset", 0, 0, c_reset, "reset", NULL},
	{"cpu", 0, 0, c_cpu, "cpu", NULL},
	{"uart", 0, 0, NULL, "uart", uart_report},
	{"help", 0, 1, c_help, "help [COMMAND]", help_report},
	{"quit", 0, 0, c_quit, "quit", NULL},
};
#define N_COMMANDS (sizeof commands / sizeof commands[0])

static const command_t *find(const char *name)
{
	for (size_t i = 0; i < N_COMMANDS; i++)
		if (!strcmp(name, commands[i].name))
			return &commands[i];
	return NULL;
}

static size_t list_names(char *b, size_t n)
{
	size_t k = 0;
	for (size_t i = 0; i < N_COMMANDS && k < n; i++)
		k += (size_t)snprintf(b + k, n - k, "%s%s", i ? " " : "", commands[i].name);
	return k;
}

static void help_report(char *buf, size_t n)
{
	size_t k = (size_t)snprintf(buf, n, "ok help ");
	list_names(buf + k, n - k);
}

static run_t c_help(int argc, char **argv, out_t *o)
{
	(void)argc;
	const command_t *c = find(argv[1]);
	if (!c)
		return range(o, "no such command");
	return reply(o, "ok help %s usage: %s", c->name, c->usage);
}

int commands_execute(int argc, char **argv, char *buf, size_t n)
{
	out_t o = {buf, n, NULL};
	buf[0] = 0;
	const command_t *c = find(argv[0]);
	if (!c) {
		char names[512];
		list_names(names, sizeof names);
		reply(&o, "err syntax unknown command '%.32s' (%s)", argv[0], names);
		return 0;
	}
	o.usage = c->usage;
	if (argc - 1 < c->min_args || argc - 1 > c->max_args) {
		syntax(&o);
		return 0;
	}
	if (argc == 1 && c->report) {
		c->report(buf, n);
		return 0;
	}
	return c->run(argc, argv, &o) == RUN_QUIT;
}
