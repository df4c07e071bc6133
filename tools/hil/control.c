/* control.c: the rig's line-based control channel (docs/rig.md): stdin/stdout or one Unix-socket client.
 * Served from the sim thread between simulation slices; one reply line per request line. */
#include "rig.h"
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#define LINE_MAX_LEN 255
#define WRITE_TIMEOUT_MS 5000

int g_control_eof;

static int in_fd = -1, out_fd = -1, listen_fd = -1;
static char sock_path[108];
static char inbuf[4096];
static size_t inlen;
static int discarding;             /* inside an over-long line */
static char reply[160 * 1024];
static char hello[2][1024];         /* start-up events, repeated to every socket client */

static void drop_client(void)
{
	if (listen_fd >= 0 && in_fd >= 0) {
		close(in_fd);
		in_fd = out_fd = -1;
		inlen = 0;
		discarding = 0;
	}
}

static int write_all(const char *p, size_t n)
{
	while (n) {
		ssize_t w = write(out_fd, p, n);
		if (w > 0) {
			p += w;
			n -= (size_t)w;
			continue;
		}
		if (w < 0 && (errno == EAGAIN || errno == EINTR)) {
			struct pollfd pf = {.fd = out_fd, .events = POLLOUT};
			if (poll(&pf, 1, WRITE_TIMEOUT_MS) > 0)
				continue;
		}
		return -1;
	}
	return 0;
}

static void send_line(const char *s)
{
	if (out_fd < 0)
		return;
	if (write_all(s, strlen(s)) == 0 && write_all("\n", 1) == 0)
		return;
	/* reader gone or stuck for 5 s: give up on it rather than hang the simulation */
	rig_log("control: cannot write (%s), dropping the client", strerror(errno));
	if (listen_fd >= 0)
		drop_client();
	else
		g_control_eof = 1, out_fd = -1;
}

void control_event(const char *fmt, ...)
{
	char buf[1024];
	va_list ap;
	va_start(ap, fmt);
	int k = snprintf(buf, sizeof buf, "event ");
	vsnprintf(buf + k, sizeof buf - (size_t)k, fmt, ap);
	va_end(ap);
	if (strncmp(buf, "event pty ", 10) == 0)
		snprintf(hello[0], sizeof hello[0], "%s", buf);
	else if (strncmp(buf, "event ready ", 12) == 0)
		snprintf(hello[1], sizeof hello[1], "%s", buf);
	send_line(buf);
	if (listen_fd >= 0 && (strncmp(buf, "event pty", 9) == 0 || strncmp(buf, "event ready", 11) == 0))
		fprintf(stderr, "%s\n", buf);   /* socket mode: discoverable without connecting */
}

int control_init(const char *path)
{
	if (!path) {
		in_fd = 0;
		out_fd = dup(1);          /* keep the real stdout for us; fd 1 then goes to stderr */
		if (out_fd < 0 || dup2(2, 1) < 0)
			return -1;
		/* non-blocking, so a reader that stops reading costs a bounded wait (WRITE_TIMEOUT_MS), not a hang */
		fcntl(out_fd, F_SETFL, fcntl(out_fd, F_GETFL) | O_NONBLOCK);
		fcntl(in_fd, F_SETFL, fcntl(in_fd, F_GETFL) | O_NONBLOCK);
		return 0;
	}
	struct sockaddr_un a = {.sun_family = AF_UNIX};
	if (strlen(path) >= sizeof a.sun_path) {
		fprintf(stderr, "crawler-rig: --control path too long\n");
		return -1;
	}
	snprintf(a.sun_path, sizeof a.sun_path, "%s", path);
	snprintf(sock_path, sizeof sock_path, "%s", path);
	listen_fd = socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
	unlink(path);
	if (listen_fd < 0 || bind(listen_fd, (struct sockaddr *)&a, sizeof a) != 0 || listen(listen_fd, 1) != 0) {
		fprintf(stderr, "crawler-rig: control socket %s: %s\n", path, strerror(errno));
		return -1;
	}
	dup2(2, 1);
	return 0;
}

void control_poll_fds(int *fds, int *n)
{
	*n = 0;
	if (listen_fd >= 0 && in_fd < 0)
		fds[(*n)++] = listen_fd;
	if (in_fd >= 0 && !g_control_eof)
		fds[(*n)++] = in_fd;
}

void control_close(void)
{
	if (listen_fd >= 0) {
		drop_client();
		close(listen_fd);
		unlink(sock_path);
	}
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

#define REPLY(...) snprintf(reply, sizeof reply, __VA_ARGS__)
#define ERR_SYNTAX(usage) REPLY("err syntax usage: %s", usage)
#define ERR_RANGE(what) REPLY("err range %s", what)

static int fault_ptr(const char *name, int **p)
{
	static const struct { const char *n; int *v; } f[] = {
		{"inh_float", &g_fault_inh_float}, {"servo_unpowered", &g_fault_servo_unpowered},
		{"imu_absent", &g_fault_imu_absent}, {"imu_stuck", &g_fault_imu_stuck},
	};
	for (size_t i = 0; i < sizeof f / sizeof f[0]; i++)
		if (strcmp(name, f[i].n) == 0) {
			*p = f[i].v;
			return 0;
		}
	return -1;
}

static int parse_range_tok(const char *t, int *has, double *mm)
{
	if (strcmp(t, "none") == 0) {
		*has = 0;
		*mm = 0;
		return 0;
	}
	*has = 1;
	return p_double(t, 0, 10000, mm);
}

static void fmt_range(char *b, size_t n, int s)
{
	if (g_sonar[s].has_target)
		snprintf(b, n, "%g", g_sonar[s].range_mm);
	else
		snprintf(b, n, "none");
}

/* returns 1 on quit */
static int execute(int argc, char **argv)
{
	const char *c = argv[0];
	reply[0] = 0;
	if (!strcmp(c, "ping")) {
		if (argc != 1) return ERR_SYNTAX("ping"), 0;
		REPLY("ok pong");
	} else if (!strcmp(c, "time")) {
		if (argc != 1) return ERR_SYNTAX("time"), 0;
		REPLY("ok t_us=%llu cycle=%llu", (unsigned long long)clock_us(), (unsigned long long)clock_cycles());
	} else if (!strcmp(c, "speed")) {
		double x;
		if (argc == 1) {
			rig_speed_report(reply, sizeof reply);
		} else if (argc == 2) {
			if (p_double(argv[1], 0, 1000, &x)) return ERR_RANGE("speed 0..1000 (0 = free-running)"), 0;
			rig_speed_set(x);
			REPLY("ok target=%g", x);
		} else {
			ERR_SYNTAX("speed [X]");
		}
	} else if (!strcmp(c, "range")) {
		long long s;
		int has;
		double mm;
		char b[32];
		if (argc != 3) return ERR_SYNTAX("range S MM|none"), 0;
		if (p_long(argv[1], 0, 3, &s)) return ERR_RANGE("sensor 0..3"), 0;
		if (parse_range_tok(argv[2], &has, &mm)) return ERR_RANGE("distance 0..10000 mm or none"), 0;
		sonar_cmd_range((int)s, has, mm);
		fmt_range(b, sizeof b, (int)s);
		REPLY("ok range %lld=%s", s, b);
	} else if (!strcmp(c, "ranges")) {
		int has[4];
		double mm[4];
		char b[4][32];
		if (argc == 1) {
			for (int i = 0; i < 4; i++)
				fmt_range(b[i], sizeof b[i], i);
			REPLY("ok ranges %s,%s,%s,%s noise=%g,%g,%g,%g", b[0], b[1], b[2], b[3], g_sonar[0].sigma_mm,
					g_sonar[1].sigma_mm, g_sonar[2].sigma_mm, g_sonar[3].sigma_mm);
			return 0;
		}
		if (argc != 5) return ERR_SYNTAX("ranges [A B C D] (each MM or none)"), 0;
		for (int i = 0; i < 4; i++)
			if (parse_range_tok(argv[1 + i], &has[i], &mm[i]))
				return ERR_RANGE("distance 0..10000 mm or none"), 0;
		for (int i = 0; i < 4; i++) {
			sonar_cmd_range(i, has[i], mm[i]);
			fmt_range(b[i], sizeof b[i], i);
		}
		REPLY("ok ranges %s,%s,%s,%s", b[0], b[1], b[2], b[3]);
	} else if (!strcmp(c, "noise")) {
		long long s = 0;
		double sg;
		int all;
		if (argc != 3) return ERR_SYNTAX("noise S|all SIGMA_MM"), 0;
		all = !strcmp(argv[1], "all");
		if (!all && p_long(argv[1], 0, 3, &s)) return ERR_RANGE("sensor 0..3 or all"), 0;
		if (p_double(argv[2], 0, 1000, &sg)) return ERR_RANGE("sigma 0..1000 mm"), 0;
		for (int i = 0; i < 4; i++)
			if (all || i == s)
				sonar_set_noise(i, sg);
		if (all)
			REPLY("ok noise all=%g", sg);
		else
			REPLY("ok noise %lld=%g", s, sg);
	} else if (!strcmp(c, "seed")) {
		uint64_t v;
		if (argc != 2) return ERR_SYNTAX("seed N"), 0;
		if (p_u64(argv[1], &v)) return ERR_RANGE("seed: unsigned 64-bit integer"), 0;
		sonar_seed(v);
		REPLY("ok seed=%llu", (unsigned long long)v);
	} else if (!strcmp(c, "echo_delay")) {
		double v;
		if (argc != 2) return ERR_SYNTAX("echo_delay US"), 0;
		if (p_double(argv[1], 0, 30000, &v)) return ERR_RANGE("echo_delay 0..30000 us"), 0;
		g_echo_delay_us = v;
		REPLY("ok echo_delay_us=%g", v);
	} else if (!strcmp(c, "sound")) {
		double v;
		if (argc != 2) return ERR_SYNTAX("sound MPS"), 0;
		if (p_double(argv[1], 100, 1000, &v)) return ERR_RANGE("sound 100..1000 m/s"), 0;
		g_sound_mps = v;
		REPLY("ok sound_mps=%g", v);
	} else if (!strcmp(c, "sonar")) {
		if (argc != 1) return ERR_SYNTAX("sonar"), 0;
		REPLY("ok pings=%u,%u,%u,%u short=%u busy=%u last_us=%u,%u,%u,%u echo_delay_us=%g sound_mps=%g",
				g_sonar[0].pings, g_sonar[1].pings, g_sonar[2].pings, g_sonar[3].pings, g_sonar_short, g_sonar_busy,
				g_sonar[0].last_width_us, g_sonar[1].last_width_us, g_sonar[2].last_width_us,
				g_sonar[3].last_width_us, g_echo_delay_us, g_sound_mps);
	} else if (!strcmp(c, "mux")) {
		if (argc != 1) return ERR_SYNTAX("mux"), 0;
		sonar_mux_report(reply, sizeof reply);
	} else if (!strcmp(c, "imu")) {
		if (argc == 1) {
			mpu_report(reply, sizeof reply);
		} else if (argc == 8) {
			int16_t v[7];
			for (int i = 0; i < 7; i++) {
				long long x;
				if (p_long(argv[1 + i], -32768, 32767, &x)) return ERR_RANGE("imu values -32768..32767"), 0;
				v[i] = (int16_t)x;
			}
			mpu_set_raw(v);
			REPLY("ok imu");
		} else {
			ERR_SYNTAX("imu [AX AY AZ GX GY GZ TEMP]");
		}
	} else if (!strcmp(c, "gyro")) {
		if (argc == 1) {
			mpu_gyro_report(reply, sizeof reply);
		} else if (argc == 2 && !strcmp(argv[1], "clear")) {
			mpu_gyro_clear();
			REPLY("ok gyro clear");
		} else if (argc == 3) {
			long long gz, us;
			if (p_long(argv[1], -32768, 32767, &gz)) return ERR_RANGE("gyro rate -32768..32767"), 0;
			if (p_long(argv[2], 1, 10000000, &us)) return ERR_RANGE("gyro duration 1..10000000 us"), 0;
			if (mpu_gyro_push((int16_t)gz, (uint32_t)us)) return ERR_RANGE("gyro queue full (64 segments playing)"), 0;
			mpu_gyro_report(reply, sizeof reply);
		} else {
			ERR_SYNTAX("gyro [GZ US | clear]");
		}
	} else if (!strcmp(c, "fault")) {
		int *p;
		if (argc == 1) {
			REPLY("ok fault inh_float=%s servo_unpowered=%s imu_absent=%s imu_stuck=%s",
					g_fault_inh_float ? "on" : "off", g_fault_servo_unpowered ? "on" : "off",
					g_fault_imu_absent ? "on" : "off", g_fault_imu_stuck ? "on" : "off");
		} else if (argc == 3) {
			if (fault_ptr(argv[1], &p)) return ERR_RANGE("fault inh_float|servo_unpowered|imu_absent|imu_stuck"), 0;
			if (strcmp(argv[2], "on") && strcmp(argv[2], "off")) return ERR_RANGE("fault state on|off"), 0;
			*p = !strcmp(argv[2], "on");
			sonar_update();      /* inh_float acts on the mux at once */
			REPLY("ok fault %s=%s", argv[1], argv[2]);
		} else {
			ERR_SYNTAX("fault [NAME on|off]");
		}
	} else if (!strcmp(c, "servo")) {
		if (argc == 1) {
			servo_report(reply, sizeof reply);
		} else if (argc == 2 && !strcmp(argv[1], "trace")) {
			servo_trace(0, 0, reply, sizeof reply);
		} else if (argc == 4 && !strcmp(argv[1], "trace") && !strcmp(argv[2], "since")) {
			uint64_t t;
			if (p_u64(argv[3], &t)) return ERR_RANGE("since: time in us"), 0;
			servo_trace(t, 1, reply, sizeof reply);
		} else {
			ERR_SYNTAX("servo [trace [since T]]");
		}
	} else if (!strcmp(c, "stack")) {
		if (argc != 1) return ERR_SYNTAX("stack"), 0;
		ram_report(g_avr, reply, sizeof reply);
	} else if (!strcmp(c, "eeprom")) {
		long long a, l = 1;
		uint8_t b[128];
		if (argc < 2 || argc > 3) return ERR_SYNTAX("eeprom ADDR [LEN]"), 0;
		if (p_long(argv[1], 0, g_avr->e2end, &a)) return ERR_RANGE("address 0..e2end"), 0;
		if (argc == 3 && p_long(argv[2], 1, 128, &l)) return ERR_RANGE("length 1..128"), 0;
		if (eeprom_read(g_avr, (uint32_t)a, b, (size_t)l)) return ERR_RANGE("beyond the EEPROM"), 0;
		int k = REPLY("ok eeprom addr=0x%03llx ", a);
		for (long long i = 0; i < l; i++)
			k += snprintf(reply + k, sizeof reply - (size_t)k, "%02x", b[i]);
	} else if (!strcmp(c, "eeprom_write")) {
		long long a;
		uint8_t b[128];
		size_t l;
		if (argc != 3) return ERR_SYNTAX("eeprom_write ADDR HEX"), 0;
		if (p_long(argv[1], 0, g_avr->e2end, &a)) return ERR_RANGE("address 0..e2end"), 0;
		if (hex_decode(argv[2], b, sizeof b, &l)) return ERR_RANGE("hex: 1..128 bytes, even digit count"), 0;
		if (eeprom_write(g_avr, (uint32_t)a, b, l)) return ERR_RANGE("beyond the EEPROM"), 0;
		REPLY("ok eeprom_write addr=0x%03llx n=%zu", a, l);
	} else if (!strcmp(c, "reset")) {
		if (argc != 1) return ERR_SYNTAX("reset"), 0;
		REPLY("ok reset");
		send_line(reply);
		reply[0] = 0;
		rig_reset_avr();
		return 0;
	} else if (!strcmp(c, "cpu")) {
		static const char *st[] = {"limbo", "stopped", "running", "sleeping", "step", "step_done", "done", "crashed"};
		if (argc != 1) return ERR_SYNTAX("cpu"), 0;
		unsigned sp = g_avr->data[0x5D] | (g_avr->data[0x5E] << 8);
		int k = g_avr->state;
		REPLY("ok cpu pc=0x%05x sp=0x%04x sreg=0x%02x state=%s halted=%d", g_avr->pc, sp, g_avr->data[0x5F],
				k >= 0 && k < 8 ? st[k] : "?", rig_halted());
	} else if (!strcmp(c, "uart")) {
		if (argc != 1) return ERR_SYNTAX("uart"), 0;
		uart_report(reply, sizeof reply);
	} else if (!strcmp(c, "quit")) {
		if (argc != 1) return ERR_SYNTAX("quit"), 0;
		REPLY("ok bye");
		send_line(reply);
		reply[0] = 0;
		return 1;
	} else {
		REPLY("err syntax unknown command '%.32s' (ping time speed range ranges noise seed echo_delay sound "
				"sonar mux imu gyro fault servo stack eeprom eeprom_write reset cpu uart quit)", c);
	}
	return 0;
}

static int handle_line(char *line)
{
	char *argv[16];
	int argc = 0;
	size_t l = strlen(line);
	if (l && line[l - 1] == '\r')
		line[--l] = 0;
	for (char *t = strtok(line, " \t"); t; t = strtok(NULL, " \t")) {
		if (argc == 16) {
			send_line("err syntax too many arguments");
			return 0;
		}
		argv[argc++] = t;
	}
	if (argc == 0) {
		send_line("err syntax empty line");
		return 0;
	}
	int q = execute(argc, argv);
	if (reply[0])
		send_line(reply);
	return q;
}

int control_service(void)
{
	if (listen_fd >= 0 && in_fd < 0) {
		int c = accept4(listen_fd, NULL, NULL, SOCK_NONBLOCK | SOCK_CLOEXEC);
		if (c >= 0) {
			in_fd = out_fd = c;
			for (int i = 0; i < 2; i++)
				if (hello[i][0])
					send_line(hello[i]);
		}
	}
	if (in_fd < 0 || g_control_eof)
		return 0;
	for (;;) {
		ssize_t r = read(in_fd, inbuf + inlen, sizeof inbuf - inlen);
		if (r == 0) {
			if (listen_fd >= 0)
				drop_client();
			else
				g_control_eof = 1;
			return 0;
		}
		if (r < 0)
			break;
		inlen += (size_t)r;
		char *start = inbuf, *nl;
		while ((nl = memchr(start, '\n', inlen - (size_t)(start - inbuf)))) {
			*nl = 0;
			if (discarding || (size_t)(nl - start) > LINE_MAX_LEN) {
				send_line("err syntax line longer than 255 bytes");
				discarding = 0;
			} else if (handle_line(start)) {
				return 1;
			}
			start = nl + 1;
			if (in_fd < 0)
				return 0;
		}
		inlen -= (size_t)(start - inbuf);
		memmove(inbuf, start, inlen);
		if (inlen > LINE_MAX_LEN) {     /* over-long line: drop what we have, answer at its LF */
			discarding = 1;
			inlen = 0;
		}
		if (inlen == sizeof inbuf)
			inlen = 0;
	}
	return 0;
}
