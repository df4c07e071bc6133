/* mpu6050.c: an MPU-6050 on the AVR's TWI at 0x68 (8-bit 0xD0/0xD1), the register behaviour that matters:
 * asleep at reset (PWR_MGMT_1 = 0x40), WHO_AM_I = 0x68, register pointer with auto-increment, big-endian data
 * registers 0x3B..0x48 that freeze while asleep, DEVICE_RESET. Faults: absent (no ACK), stuck (holds the bus).
 * The gyro's z rate can also carry (rate, duration) segments that play from the moment they are pushed, in
 * simulated time, and add up where they overlap (mpu_gyro_push): the twin's world knows a body rotation only after
 * the servo frames that made it, so it hands each rotation over as a segment whose rate times duration is that
 * rotation, and the firmware's sum of the rate sees all of it, late by the push only. A segment pushed to the queue
 * (mpu_gyro_push's queue) starts when the last one playing ends instead: the world's segments, one a poll, then
 * follow each other as the body's rate did, with no overlap (twice the rate) or hole between them.
 * The part's own errors on the z rate (mpu_gyro_errors): a zero-rate offset and white rate noise drawn per sample
 * of the part's 8 kHz gyro output (DLPF_CFG 0, the reset value), from a counter-based generator of the sample's
 * index and a seed, so a read sees the noise of the sample it latches, the same however often it is read. */
#include "rig.h"
#include <avr_twi.h>
#include <sim_cycle_timers.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#define MPU_ADDR7 0x68
#define REG_DATA 0x3B
#define REG_DATA_END 0x48
#define GZ 12                     /* GYRO_ZOUT_H - REG_DATA: the z rate's offset in the data registers */
#define REG_SMPLRT_DIV 0x19
#define REG_CONFIG 0x1A               /* DLPF_CFG in bits 2..0 */
#define REG_PWR_MGMT_1 0x6B
#define GYRO_SAMPLE_US 125            /* the gyro output rate with DLPF_CFG 0: 8 kHz */
#define REG_WHO_AM_I 0x75
#define PWR_SLEEP 0x40
#define PWR_RESET 0x80

int g_fault_imu_absent, g_fault_imu_stuck;

static avr_t *avr;
static avr_irq_t *irq;           /* [0] = to the AVR (TWI input), [1] = from the AVR (TWI output) */
static avr_io_t *twi_io;         /* the AVR's TWI module: param of its state timers */
static uint8_t reg[128];
static uint8_t live[14];         /* values set over the control channel (0x3B..0x48) */
static uint8_t frozen[14];       /* what the data registers show while asleep */
static int selected, first_write;
int g_mpu_stuck_pending;
static uint8_t ptr, sla;
static uint32_t n_reads, n_writes, n_nacks;

static int16_t be16(const uint8_t *b)
{
	return (int16_t)(((uint16_t)b[0] << 8) | b[1]);
}

static void put_be16(uint8_t *b, int16_t v)
{
	b[0] = (uint8_t)((uint16_t)v >> 8);
	b[1] = (uint8_t)((uint16_t)v & 0xFF);
}

#define GYRO_SEGMENTS 64
static struct { int16_t gz; uint64_t start_us, end_us; } gq[GYRO_SEGMENTS];
static unsigned gq_len;
static uint32_t gq_pushed;
static int64_t gq_pushed_lsb_us;   /* sum of rate x duration over the segments pushed (LSB us) */
static uint8_t gz_latch[2];
static int64_t zro_mlsb;           /* the z rate's zero-rate offset, 1/1000 LSB */
static int64_t noise_mlsb;         /* the white noise's sigma per sample, 1/1000 LSB */
static uint64_t noise_seed;
static uint8_t last_read = 0xFF;

static uint64_t mix64(uint64_t z)
{
	z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
	z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
	return z ^ (z >> 31);
}

/* N(0, 1) of sample k: Box-Muller on two splitmix64 outputs of (seed, k); u1 in (0, 1] so log() is finite */
static double sample_gauss(uint64_t k)
{
	uint64_t base = mix64(noise_seed + 0x9E3779B97F4A7C15ull) ^ (k * 0xD1B54A32D192ED03ull);
	double u1 = ((mix64(base) >> 11) + 1.0) / 9007199254740993.0;
	double u2 = (mix64(base ^ 0xA0761D6478BD642Full) >> 11) / 9007199254740992.0;
	return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

/* The part's own error in the sample at simulated time now (whole LSB): its zero-rate offset plus its noise */
static int32_t part_error_lsb(uint64_t now)
{
	double e = (double)zro_mlsb;
	if (noise_mlsb)
		e += (double)noise_mlsb * sample_gauss(now / GYRO_SAMPLE_US);
	return (int32_t)llround(e / 1000.0);
}

/* The z rate at simulated time now: the value set with `imu`, plus the part's own error (mpu_gyro_errors), plus
 * the rates of the segments playing, which overlap when one is pushed before the last has ended (a poll's
 * rotation does not wait for the one before), clipped to the part's range. */
static int16_t gyro_z_at(uint64_t now)
{
	int32_t z = be16(live + GZ) + part_error_lsb(now);
	unsigned n = 0;
	for (unsigned i = 0; i < gq_len; i++) {
		if (gq[i].end_us <= now)
			continue;                  /* played out */
		if (gq[i].start_us <= now)
			z += gq[i].gz;             /* a queued one may not have started yet */
		gq[n++] = gq[i];
	}
	gq_len = n;
	return (int16_t)(z > 32767 ? 32767 : z < -32768 ? -32768 : z);
}

int mpu_gyro_push(int16_t gz, uint32_t duration_us, int queue)
{
	uint64_t now = clock_us();
	gyro_z_at(now);                /* drop what has played */
	if (gq_len == GYRO_SEGMENTS)
		return -1;
	uint64_t start = now;
	for (unsigned i = 0; queue && i < gq_len; i++)
		if (gq[i].end_us > start)
			start = gq[i].end_us;  /* after the last one playing */
	gq[gq_len].gz = gz;
	gq[gq_len].start_us = start;
	gq[gq_len].end_us = start + duration_us;
	gq_len++;
	gq_pushed++;
	gq_pushed_lsb_us += (int64_t)gz * duration_us;
	return 0;
}

void mpu_gyro_clear(void)
{
	gq_len = 0;
}

void mpu_gyro_errors(int64_t zro, int64_t sigma, uint64_t seed, int reseed)
{
	zro_mlsb = zro;
	noise_mlsb = sigma;
	if (reseed)
		noise_seed = seed;
}

void mpu_gyro_errors_report(char *buf, size_t n)
{
	snprintf(buf, n, "ok gyro_errors zro_mlsb=%lld sigma_mlsb=%lld seed=%llu sample_us=%d dlpf_cfg=%u smplrt_div=%u",
			(long long)zro_mlsb, (long long)noise_mlsb, (unsigned long long)noise_seed, GYRO_SAMPLE_US,
			reg[REG_CONFIG] & 7u, reg[REG_SMPLRT_DIV]);
}

void mpu_gyro_report(char *buf, size_t n)
{
	uint64_t now = clock_us();
	int16_t z = gyro_z_at(now);
	uint64_t until = now;
	for (unsigned i = 0; i < gq_len; i++)
		if (gq[i].end_us > until)
			until = gq[i].end_us;
	snprintf(buf, n, "ok gyro playing=%u until_us=%llu pushed=%u pushed_lsb_us=%lld gz_now=%d", gq_len,
			(unsigned long long)until, gq_pushed, (long long)gq_pushed_lsb_us, z);
}

static int asleep(void)
{
	return (reg[REG_PWR_MGMT_1] & PWR_SLEEP) != 0;
}

static void regs_reset(void)
{
	memset(reg, 0, sizeof reg);
	memset(frozen, 0, sizeof frozen);
	reg[REG_PWR_MGMT_1] = PWR_SLEEP;
	reg[REG_WHO_AM_I] = 0x68;
}

static uint8_t reg_read(uint8_t r)
{
	r &= 0x7F;
	uint8_t prev = last_read;
	last_read = r;
	if (r >= REG_DATA && r <= REG_DATA_END) {
		if (asleep())
			return frozen[r - REG_DATA];
		unsigned i = r - REG_DATA;
		if (i == GZ || (i == GZ + 1 && prev != REG_DATA + GZ))
			put_be16(gz_latch, gyro_z_at(clock_us()));  /* one sample for both bytes, as the part latches */
		if (i == GZ || i == GZ + 1)
			return gz_latch[i - GZ];
		return live[i];
	}
	return reg[r];
}

static void reg_write(uint8_t r, uint8_t v)
{
	r &= 0x7F;
	if (r == REG_WHO_AM_I || (r >= REG_DATA && r <= REG_DATA_END))
		return;                     /* read-only */
	if (r == REG_PWR_MGMT_1) {
		if (v & PWR_RESET) {
			regs_reset();           /* DEVICE_RESET: defaults, bit clears itself */
			return;
		}
		if (!asleep() && (v & PWR_SLEEP)) {
			memcpy(frozen, live, sizeof frozen);
			put_be16(frozen + GZ, gyro_z_at(clock_us()));
		}
	}
	reg[r] = v;
}

static void reply(uint8_t msg, uint8_t data)
{
	avr_raise_irq(irq + TWI_IRQ_INPUT, avr_twi_irq_msg(msg, sla, data));
}

static void twi_in(avr_irq_t *i, uint32_t value, void *param)
{
	(void)i; (void)param;
	avr_twi_msg_irq_t m;
	m.u.v = value;

	if (m.u.twi.msg & TWI_COND_STOP)
		selected = 0;
	if (m.u.twi.msg & TWI_COND_START) {
		selected = 0;
		if ((m.u.twi.addr >> 1) == MPU_ADDR7) {
			if (g_fault_imu_absent) {
				n_nacks++;          /* no ACK: the master sees SLA NACK */
				return;
			}
			selected = 1;
			sla = m.u.twi.addr;
			first_write = 1;    /* the register pointer survives a repeated START */
			reply(TWI_COND_ACK, 1);
		}
		return;
	}
	if (!selected)
		return;
	if (m.u.twi.msg & (TWI_COND_WRITE | TWI_COND_READ)) {
		if (g_fault_imu_stuck) {
			/* holding SCL: the byte never completes (see mpu_after_run) */
			g_mpu_stuck_pending = 1;
			return;
		}
	}
	if (m.u.twi.msg & TWI_COND_WRITE) {
		reply(TWI_COND_ACK, 1);
		if (first_write)
			ptr = m.u.twi.data & 0x7F;
		else
			reg_write(ptr++, m.u.twi.data);
		first_write = 0;
		n_writes++;
		ptr &= 0x7F;
	}
	if (m.u.twi.msg & TWI_COND_READ) {
		reply(TWI_COND_READ, reg_read(ptr++));
		ptr &= 0x7F;
		n_reads++;
	}
}

void mpu_after_run(void)
{
	/* simavr's TWI schedules TWINT through a cycle timer right after our callback returned;
	 * a slave that holds the bus means that interrupt never comes, so drop that timer. */
	if (!g_mpu_stuck_pending || !twi_io)
		return;
	g_mpu_stuck_pending = 0;
	for (avr_cycle_timer_slot_p t = avr->cycle_timers.timer; t;) {
		avr_cycle_timer_slot_p next = t->next;
		if (t->param == (void *)twi_io) {
			avr_cycle_timer_cancel(avr, t->timer, t->param);
			next = avr->cycle_timers.timer;    /* list changed: rescan */
		}
		t = next;
	}
}

void mpu_init(avr_t *a)
{
	static const char *names[2] = {"8>mpu.in", "32<mpu.out"};
	avr = a;
	irq = avr_alloc_irq(&avr->irq_pool, 0, 2, names);
	avr_irq_register_notify(irq + TWI_IRQ_OUTPUT, twi_in, NULL);
	avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), irq + TWI_IRQ_OUTPUT);
	avr_connect_irq(irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
	for (avr_io_t *io = avr->io_port; io; io = io->next)
		if (io->kind && strcmp(io->kind, "twi") == 0)
			twi_io = io;
	regs_reset();
}

void mpu_reset(void)
{
	/* the AVR reset does not power-cycle the sensor: registers stay, the bus transfer ends */
	selected = 0;
	g_mpu_stuck_pending = 0;
}

void mpu_set_raw(const int16_t v[7])
{
	/* v in command order ax ay az gx gy gz temp; registers hold accel, temp, gyro */
	static const int slot[7] = {0, 1, 2, 4, 5, 6, 3};
	for (int i = 0; i < 7; i++) {
		live[2 * slot[i]] = (uint8_t)((uint16_t)v[i] >> 8);
		live[2 * slot[i] + 1] = (uint8_t)((uint16_t)v[i] & 0xFF);
	}
}

void mpu_report(char *buf, size_t n)
{
	snprintf(buf, n, "ok imu ax=%d ay=%d az=%d gx=%d gy=%d gz=%d temp=%d pwr_mgmt_1=0x%02x asleep=%d "
			"reads=%u writes=%u nacks=%u",
			be16(live), be16(live + 2), be16(live + 4), be16(live + 8), be16(live + 10), be16(live + 12),
			be16(live + 6), reg[REG_PWR_MGMT_1], asleep(), n_reads, n_writes, n_nacks);
}
