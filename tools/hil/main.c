/* main.c: crawler-rig — the firmware ELF on a simulated ATmega32U4 with the crawler's parts, paced to the
 * wall clock (or free-running), served by a text control channel (docs/rig.md). */
#include "rig.h"
#include <sim_elf.h>
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define SLICE_CYCLES (1000u * CYCLES_PER_US)   /* serve the channels every simulated millisecond */
#define MCUSR 0x54
#define WDRF_BIT 3
#define PORF_BIT 0
#define EXTRF_BIT 1
#define MAX_LAG_US 100000                     /* behind by more: stop trying to catch up */

avr_t *g_avr;
double g_speed_target = 1.0;
int g_quiet;

static volatile sig_atomic_t got_signal;
static void (*core_reset)(avr_t *);
static int reset_seen, halted, held;
static const char *reset_cause;               /* set by the rig's own resets; NULL: the core's (watchdog) */
static uint64_t anchor_wall, anchor_sim, start_wall, start_sim;
static uint64_t win_wall, win_sim;
static double win_ratio = -1;
/* the lease (command `lease US`): simulated time runs at most lease_us past the last renewal (a `servo trace`, the
 * world's poll), so a world on a busy host never falls behind the core by more; 0 = no lease */
static uint64_t lease_us, lease_until, lease_stalls, lease_stalled_us, lease_stall_wall;
static int lease_stalled;

void rig_log(const char *fmt, ...)
{
	if (g_quiet)
		return;
	va_list ap;
	va_start(ap, fmt);
	fprintf(stderr, "crawler-rig: ");
	vfprintf(stderr, fmt, ap);
	fprintf(stderr, "\n");
	va_end(ap);
}

static void logger(avr_t *avr, const int level, const char *fmt, va_list ap)
{
	(void)avr;
	/* simavr's own messages: stderr only, stdout belongs to the control channel */
	if (level <= LOG_WARNING && !g_quiet)
		vfprintf(stderr, fmt, ap);
}

static void reanchor(void)
{
	anchor_wall = wall_us();
	anchor_sim = clock_us();
}

static void no_sleep(avr_t *avr, avr_cycle_count_t howlong)
{
	(void)avr; (void)howlong;   /* pacing is ours (main loop), not simavr's usleep */
}

static void reset_hook(avr_t *avr)
{
	clock_note_reset();
	if (core_reset)
		core_reset(avr);
	ram_paint(avr);
	sonar_reset();
	servo_reset();
	mpu_reset();
	twi_fix_reset();
	uart_reset();
	reset_seen = 1;
}

static void reset_with(const char *cause, int mcusr_bit)
{
	reset_cause = cause;
	avr_reset(g_avr);
	if (mcusr_bit >= 0)
		g_avr->data[MCUSR] |= (uint8_t)(1u << mcusr_bit);
	halted = 0;
}

void rig_reset_avr(void)
{
	reset_with("command", PORF_BIT);      /* power-on-like */
}

void rig_reset_after_flash(void)
{
	/* the Yún's run-avrdude (and a bootloader's exit) pulses the 32U4's RESET line: EXTRF */
	if (!held)
		reset_with("flash", EXTRF_BIT);
}

int rig_hold(void)
{
	if (held)
		return -1;
	reset_with("hold", -1);               /* RESET low: the pins let go at once, the core stays stopped */
	held = 1;
	reanchor();
	return 0;
}

int rig_release(void)
{
	if (!held)
		return -1;
	held = 0;
	reset_with("external", EXTRF_BIT);    /* RESET high again: the program starts with EXTRF set */
	reanchor();
	return 0;
}

int rig_halted(void) { return halted; }
int rig_held(void) { return held; }


void rig_lease_set(uint64_t us)
{
	lease_us = us;
	lease_until = clock_us() + us;
}

void rig_lease_renew(void)
{
	if (lease_us)
		lease_until = clock_us() + lease_us;
}

static int lease_expired(void)
{
	return lease_us && clock_us() >= lease_until;
}

void rig_lease_report(char *buf, size_t n)
{
	snprintf(buf, n, "ok lease_us=%llu until_us=%llu stalls=%llu stalled_wall_us=%llu",
			(unsigned long long)lease_us, (unsigned long long)lease_until, (unsigned long long)lease_stalls,
			(unsigned long long)lease_stalled_us);
}

void rig_speed_set(double x)
{
	g_speed_target = x;
	reanchor();
}

void rig_speed_report(char *buf, size_t n)
{
	uint64_t w = wall_us() - start_wall, s = clock_us() - start_sim;
	double total = w ? (double)s / (double)w : 0.0;
	double win = win_ratio >= 0 ? win_ratio : total;
	snprintf(buf, n, "ok target=%g ratio=%.4f total_ratio=%.4f sim_us=%llu wall_us=%llu", g_speed_target, win,
			total, (unsigned long long)s, (unsigned long long)w);
}

static void measure(void)
{
	uint64_t now = wall_us();
	if (now - win_wall >= 1000000) {
		win_ratio = (double)(clock_us() - win_sim) / (double)(now - win_wall);
		win_wall = now;
		win_sim = clock_us();
	}
}

/* > 0: simulated time is ahead of the paced wall clock by that many µs. Held in reset, time passes at the
 * pace, or with the wall clock when free-running (nothing runs that could set a faster pace). */
static double pacing_ahead_us(void)
{
	double speed = g_speed_target > 0 ? g_speed_target : held ? 1.0 : 0.0;
	if (speed <= 0)
		return 0;
	double due_wall = (double)(clock_us() - anchor_sim) / speed;
	return due_wall - (double)(wall_us() - anchor_wall);
}

static void on_signal(int s)
{
	got_signal = s;
}

static void after_reset(void)
{
	int wd = (g_avr->data[MCUSR] >> WDRF_BIT) & 1;
	const char *cause = reset_cause ? reset_cause : (wd ? "watchdog" : "other");
	control_event("reset cause=%s t_us=%llu", cause, (unsigned long long)clock_us());
	if (!reset_cause)
		rig_log("RESET cause=%s at t_us=%llu", cause, (unsigned long long)clock_us());
	reset_seen = 0;
	reset_cause = NULL;
}

static void wait_fds(uint64_t max_us)
{
	struct pollfd pf[4];
	int fds[3], n = 0;
	control_poll_fds(fds, &n);
	for (int i = 0; i < n; i++)
		pf[i] = (struct pollfd){.fd = fds[i], .events = POLLIN};
	pf[n++] = (struct pollfd){.fd = uart_fd(), .events = POLLIN | (uart_wants_write() ? POLLOUT : 0)};
	struct timespec ts = {.tv_sec = (time_t)(max_us / 1000000u), .tv_nsec = (long)(max_us % 1000000u) * 1000};
	ppoll(pf, (nfds_t)n, &ts, NULL);
}

/* ---- the command line: one table of options; the usage text is made from it ---- */
typedef struct {
	const char *ee_file, *ee_hex, *control, *pty_link, *elf;
	const char *ee_bytes[64];
	int n_ee_bytes;
	double seed, trace, timeout_s, sim_limit_s;
} options_t;

typedef enum { OPT_FLAG, OPT_NUMBER, OPT_TEXT, OPT_LIST } opt_kind_t;

typedef struct {
	const char *name, *value;     /* value: the metavariable of the usage text ("" for a flag) */
	opt_kind_t kind;
	size_t at;                    /* offset in options_t (OPT_TEXT/OPT_LIST/OPT_NUMBER), unless global */
	double *global;               /* OPT_NUMBER into a rig global instead */
	double lo, hi;
} option_t;

#define AT(field) offsetof(options_t, field)
static const option_t option_table[] = {
	{"--speed", "X", OPT_NUMBER, 0, &g_speed_target, 0, 1000},
	{"--control", "PATH", OPT_TEXT, AT(control), NULL, 0, 0},
	{"--pty-link", "PATH", OPT_TEXT, AT(pty_link), NULL, 0, 0},
	{"--eeprom", "FILE", OPT_TEXT, AT(ee_file), NULL, 0, 0},
	{"--eeprom-hex", "HEX", OPT_TEXT, AT(ee_hex), NULL, 0, 0},
	{"--eeprom-byte", "ADDR=VAL", OPT_LIST, 0, NULL, 0, 0},
	{"--seed", "N", OPT_NUMBER, AT(seed), NULL, 0, 9007199254740992.0},
	{"--trace", "N", OPT_NUMBER, AT(trace), NULL, 16, 1 << 22},
	{"--timeout", "S", OPT_NUMBER, AT(timeout_s), NULL, 0, 1e7},
	{"--sim-limit", "S", OPT_NUMBER, AT(sim_limit_s), NULL, 0, 1e7},
	{"--quiet", "", OPT_FLAG, 0, NULL, 0, 0},
	{"--help", "", OPT_FLAG, 0, NULL, 0, 0},
};
#define N_OPTIONS (sizeof option_table / sizeof option_table[0])

static void usage(void)
{
	char line[1024];
	size_t k = (size_t)snprintf(line, sizeof line, "usage: crawler-rig");
	for (size_t i = 0; i < N_OPTIONS; i++)
		k += (size_t)snprintf(line + k, sizeof line - k, " [%s%s%s]%s", option_table[i].name,
				*option_table[i].value ? " " : "", option_table[i].value,
				option_table[i].kind == OPT_LIST ? "..." : "");
	for (size_t i = 0; i < g_n_settings; i++)
		k += (size_t)snprintf(line + k, sizeof line - k, " [%s X]", g_settings[i].option);
	fprintf(stderr, "%s FIRMWARE.elf\ncontrol channel and options: docs/rig.md\n", line);
}

static int num_arg(const char *opt, const char *s, double lo, double hi, double *v)
{
	char *e;
	errno = 0;
	double x = strtod(s, &e);
	if (errno || e == s || *e || !isfinite(x) || x < lo || x > hi) {
		fprintf(stderr, "crawler-rig: %s: '%s' is not a number in %g..%g\n", opt, s, lo, hi);
		return -1;
	}
	*v = x;
	return 0;
}

/* 0: run; 1: exit 0 (--help); -1: exit 1 (told on stderr) */
static int parse_options(int argc, char **argv, options_t *o)
{
	*o = (options_t){.seed = 1, .trace = 8192};
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		const option_t *op = NULL;
		for (size_t k = 0; k < N_OPTIONS && !op; k++)
			if (!strcmp(a, option_table[k].name))
				op = &option_table[k];
		const setting_t *st = NULL;
		for (size_t k = 0; k < g_n_settings && !st; k++)
			if (!strcmp(a, g_settings[k].option))
				st = &g_settings[k];
		if (st) {
			if (i + 1 == argc) {
				fprintf(stderr, "crawler-rig: %s needs a value\n", a);
				return -1;
			}
			if (num_arg(a, argv[++i], st->lo, st->hi, st->value))
				return -1;
			continue;
		}
		if (!op && a[0] == '-' && a[1]) {
			fprintf(stderr, "crawler-rig: unknown option %s\n", a);
			usage();
			return -1;
		}
		if (!op) {
			if (o->elf) {
				fprintf(stderr, "crawler-rig: one firmware ELF only (got %s and %s)\n", o->elf, a);
				return -1;
			}
			o->elf = a;
			continue;
		}
		if (op->kind == OPT_FLAG) {
			if (!strcmp(a, "--help")) {
				usage();
				return 1;
			}
			g_quiet = 1;
			continue;
		}
		const char *val = i + 1 < argc ? argv[++i] : NULL;
		if (!val) {
			fprintf(stderr, "crawler-rig: %s needs a value\n", a);
			return -1;
		}
		char *field = (char *)o + op->at;
		if (op->kind == OPT_NUMBER) {
			if (num_arg(a, val, op->lo, op->hi, op->global ? op->global : (double *)(void *)field))
				return -1;
		} else if (op->kind == OPT_TEXT) {
			*(const char **)(void *)field = val;
		} else if (o->n_ee_bytes == 64) {
			fprintf(stderr, "crawler-rig: at most 64 %s options\n", a);
			return -1;
		} else {
			o->ee_bytes[o->n_ee_bytes++] = val;
		}
	}
	if (!o->elf) {
		usage();
		return -1;
	}
	return 0;
}

/* ---- start-up ---- */
static int load_core(const char *elf)
{
	avr_global_logger_set(logger);
	elf_firmware_t fw;
	memset(&fw, 0, sizeof fw);
	if (access(elf, R_OK) != 0 || elf_read_firmware(elf, &fw) != 0) {
		fprintf(stderr, "crawler-rig: cannot read firmware ELF %s\n", elf);
		return -1;
	}
	if (ram_read_symbols(elf) != 0) {
		fprintf(stderr, "crawler-rig: %s has no __heap_start/_end symbol (not an avr-gcc ELF?)\n", elf);
		return -1;
	}
	g_avr = avr_make_mcu_by_name("atmega32u4");
	if (!g_avr || avr_init(g_avr) != 0) {
		fprintf(stderr, "crawler-rig: simavr has no atmega32u4 core\n");
		return -1;
	}
	fw.frequency = RIG_F_HZ;
	avr_load_firmware(g_avr, &fw);
	g_avr->frequency = RIG_F_HZ;
	g_avr->sleep = no_sleep;
	g_avr->log = LOG_WARNING;
	flash_set_image_name(elf);
	return 0;
}

/* simavr starts the EEPROM erased (0xFF); the ELF's .eeprom section, then the options, go on top */
static int preload_eeprom(const options_t *o)
{
	char err[256];
	if (o->ee_file && eeprom_load_file(g_avr, o->ee_file, err, sizeof err) != 0) {
		fprintf(stderr, "crawler-rig: --eeprom %s\n", err);
		return -1;
	}
	if (o->ee_hex) {
		uint8_t b[1024];
		size_t l;
		if (hex_decode(o->ee_hex, b, g_avr->e2end + 1u, &l) != 0 || eeprom_write(g_avr, 0, b, l) != 0) {
			fprintf(stderr, "crawler-rig: --eeprom-hex: need an even number of hex digits, at most %u bytes\n",
					g_avr->e2end + 1u);
			return -1;
		}
	}
	for (int i = 0; i < o->n_ee_bytes; i++) {
		const char *s = o->ee_bytes[i];
		char *e1, *e2 = NULL;
		unsigned long addr = strtoul(s, &e1, 0);
		unsigned long val = *e1 == '=' ? strtoul(e1 + 1, &e2, 0) : 256;
		if (*e1 != '=' || *e2 || e1 == s || e2 == e1 + 1 || addr > g_avr->e2end || val > 255) {
			fprintf(stderr, "crawler-rig: --eeprom-byte '%s': want ADDR=VAL, ADDR 0..%u, VAL 0..255\n", s,
					g_avr->e2end);
			return -1;
		}
		uint8_t b = (uint8_t)val;
		eeprom_write(g_avr, (uint32_t)addr, &b, 1);
	}
	return 0;
}

static int attach_parts(const options_t *o)
{
	if (control_init(o->control) != 0)
		return -1;
	sonar_seed((uint64_t)o->seed);
	sonar_init(g_avr);
	servo_init(g_avr, (size_t)o->trace);
	twi_fix_init(g_avr);
	mpu_init(g_avr);
	if (uart_init(g_avr, o->pty_link) != 0)
		return -1;
	ram_paint(g_avr);
	core_reset = g_avr->reset;
	g_avr->reset = reset_hook;
	signal(SIGPIPE, SIG_IGN);
	signal(SIGINT, on_signal);
	signal(SIGTERM, on_signal);
	signal(SIGHUP, on_signal);
	return 0;
}

/* ---- running ---- */
static void on_core_stopped(int st)
{
	halted = 1;
	const char *why = st == cpu_Done ? "done" : "crashed";
	control_event("crash t_us=%llu pc=0x%05x reason=%s", (unsigned long long)clock_us(), g_avr->pc, why);
	fprintf(stderr, "crawler-rig: CRASH (%s) at t_us=%llu pc=0x%05x: AVR stopped until 'reset'\n", why,
			(unsigned long long)clock_us(), g_avr->pc);
}

/* one slice of simulated time: the core runs it, or, held in reset, it just passes */
static void run_slice(void)
{
	if (held) {
		clock_advance(SLICE_CYCLES);
		return;
	}
	/* NOTE: hot loop, one iteration per instruction: only cheap checks here */
	avr_cycle_count_t end = g_avr->cycle + SLICE_CYCLES;
	while (g_avr->cycle < end) {
		int st = avr_run(g_avr);
		if (g_mpu_stuck_pending)
			mpu_after_run();
		if (reset_seen) {
			after_reset();
			end = g_avr->cycle + SLICE_CYCLES;   /* a newer simavr zeroes avr->cycle at a reset */
		} else if (g_avr->pc == 0) {
			/* a jump to the reset vector without a reset (a corrupted return address, a null function
			 * pointer): the firmware restarts with MCUSR = 0, as on the chip */
			control_event("reset cause=jump0 t_us=%llu", (unsigned long long)clock_us());
			fprintf(stderr, "crawler-rig: RESTART by a jump to address 0 at t_us=%llu\n",
					(unsigned long long)clock_us());
		}
		if (st == cpu_Done || st == cpu_Crashed) {
			on_core_stopped(st);
			return;
		}
	}
}

/* why the rig stops, checked between slices: -1 go on, else the exit status */
static int should_exit(const options_t *o)
{
	if (got_signal) {
		rig_log("signal %d, exiting", (int)got_signal);
		return 0;
	}
	if (g_control_eof) {
		rig_log("control input closed, exiting");
		return 0;
	}
	if (o->timeout_s > 0 && wall_us() - start_wall >= (uint64_t)(o->timeout_s * 1e6)) {
		rig_log("wall-clock timeout (%g s), exiting", o->timeout_s);
		control_event("timeout t_us=%llu", (unsigned long long)clock_us());
		return 3;
	}
	if (o->sim_limit_s > 0 && clock_us() - start_sim >= (uint64_t)(o->sim_limit_s * 1e6)) {
		control_event("limit t_us=%llu", (unsigned long long)clock_us());
		return 0;
	}
	return -1;
}

/* waits until the next slice is due (or a channel has something), keeping the pace */
static void pace(void)
{
	if (halted) {
		wait_fds(50000);
		reanchor();          /* a stopped core's time stands still: no catching up after `reset` */
		return;
	}
	if (lease_expired()) {
		/* the world has not polled within its lease: simulated time stands still until it does */
		if (!lease_stalled) {
			lease_stalled = 1;
			lease_stalls++;
			lease_stall_wall = wall_us();
		}
		wait_fds(1000);
		return;
	}
	if (lease_stalled) {
		lease_stalled = 0;
		lease_stalled_us += wall_us() - lease_stall_wall;
		reanchor();          /* the wait was not simulated time: no catching up after it */
	}
	double ahead = pacing_ahead_us();
	if (ahead > 0)
		wait_fds((uint64_t)ahead);
	else if (ahead < -MAX_LAG_US)
		reanchor();
}

static int run(const options_t *o)
{
	start_wall = win_wall = wall_us();
	start_sim = win_sim = clock_us();
	reanchor();
	for (;;) {
		if (!halted && !lease_expired() && pacing_ahead_us() <= 0)  /* held in reset is not halted: time passes */
			run_slice();
		uart_service();
		if (control_service())
			return 0;
		if (reset_seen)
			after_reset();
		measure();
		int status = should_exit(o);
		if (status >= 0)
			return status;
		pace();
	}
}

int main(int argc, char **argv)
{
	options_t o;
	int r = parse_options(argc, argv, &o);
	if (r != 0)
		return r > 0 ? 0 : 1;
	if (load_core(o.elf) || preload_eeprom(&o) || attach_parts(&o))
		return 1;
	control_event("pty %s", uart_pty_name());
	control_event("ready elf=%s f_hz=%u speed=%g heap_start=0x%04x ramend=0x%04x", o.elf, RIG_F_HZ,
			g_speed_target, g_heap_start, g_avr->ramend);
	int status = run(&o);
	uart_service();
	control_close();
	uart_close();
	return status;
}
