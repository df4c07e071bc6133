/* uart.c: USART1 (Serial1, the Bridge line) to a pty. A TX byte goes to the pty when the firmware writes UDR1
 * (simavr then paces UDRE/TXC at the baud rate); RX bytes enter at most one per byte time and only while the
 * RX FIFO says XON. */
#include "rig.h"
#include <avr_uart.h>
#include <sim_cycle_timers.h>
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <stdio.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#define BUF_SIZE 65536

typedef struct {
	uint8_t b[BUF_SIZE];
	size_t head, tail;      /* head - tail = bytes held */
} ring_t;

static avr_t *avr;
static int master = -1, slave = -1;
static char name[128];
static char link_path[512];
static ring_t tx, rx;       /* tx: AVR -> pty, rx: pty -> AVR */
static int xoff, pumping;
static avr_irq_t *irq_in;
static uint64_t n_tx, n_rx, n_dropped, n_xoff;
static avr_uart_t *u1;       /* simavr's USART1 */
static int txen_was;

/* NOTE: simavr 1.6 clears UDRE when TXEN goes off and never sets it again when TXEN comes back, so a
 * driver that writes UCSR1B = 0 before configuring the port (as the firmware does) waits forever for
 * UDRE. On the real chip UDRE stays 1 while the transmit buffer is empty, whatever TXEN says. */
static void ucsrb_write(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
	(void)addr; (void)v; (void)param;
	int txen = avr_regbit_get(a, u1->txen);
	if (txen && !txen_was && u1->tx_cnt == 0 && !avr_regbit_get(a, u1->udrc.raised))
		avr_raise_interrupt(a, &u1->udrc);
	txen_was = txen;
}

static size_t ring_len(const ring_t *r) { return r->head - r->tail; }

static uint32_t baud(void)
{
	/* UBRR1 at 0xCC/0xCD, U2X1 is bit 1 of UCSR1A (0xC8) */
	unsigned ubrr = avr->data[0xCC] | ((avr->data[0xCD] & 0x0F) << 8);
	unsigned div = (avr->data[0xC8] & 0x02) ? 8 : 16;
	return RIG_F_HZ / (div * (ubrr + 1));
}

static avr_cycle_count_t rx_pump(avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)a; (void)param;
	if (ring_len(&rx) == 0) {
		pumping = 0;
		return 0;
	}
	if (!xoff) {
		uint8_t c = rx.b[rx.tail % BUF_SIZE];
		rx.tail++;
		n_rx++;
		avr_raise_irq(irq_in, c);
	}
	/* 8N1: ten bit times per byte */
	uint64_t cycles = 10ull * RIG_F_HZ / baud();
	return when + (cycles ? cycles : 1);
}

static void start_pump(void)
{
	if (pumping || ring_len(&rx) == 0)
		return;
	pumping = 1;
	avr_cycle_timer_register(avr, 1, rx_pump, NULL);
}

static void on_tx(avr_irq_t *i, uint32_t value, void *param)
{
	(void)i; (void)param;
	if (ring_len(&tx) >= BUF_SIZE) {
		n_dropped++;
		return;
	}
	tx.b[tx.head % BUF_SIZE] = (uint8_t)value;
	tx.head++;
	n_tx++;
}

static void on_xon(avr_irq_t *i, uint32_t value, void *param)
{
	(void)i; (void)value; (void)param;
	xoff = 0;
}

static void on_xoff(avr_irq_t *i, uint32_t value, void *param)
{
	(void)i; (void)value; (void)param;
	if (!xoff)
		n_xoff++;
	xoff = 1;
}

int uart_init(avr_t *a, const char *lp)
{
	avr = a;
	if (openpty(&master, &slave, name, NULL, NULL) != 0) {
		fprintf(stderr, "crawler-rig: openpty: %s\n", strerror(errno));
		return -1;
	}
	struct termios t;
	if (tcgetattr(slave, &t) == 0) {
		cfmakeraw(&t);
		tcsetattr(slave, TCSANOW, &t);
	}
	fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
	fcntl(master, F_SETFD, FD_CLOEXEC);
	fcntl(slave, F_SETFD, FD_CLOEXEC);
	if (lp) {
		snprintf(link_path, sizeof link_path, "%s", lp);
		unlink(link_path);
		if (symlink(name, link_path) != 0) {
			fprintf(stderr, "crawler-rig: symlink %s: %s\n", link_path, strerror(errno));
			link_path[0] = 0;
		}
	}
	for (avr_io_t *io = avr->io_port; io; io = io->next)
		if (io->kind && !strcmp(io->kind, "uart") && ((avr_uart_t *)io)->name == '1')
			u1 = (avr_uart_t *)io;
	if (!u1) {
		fprintf(stderr, "crawler-rig: simavr's atmega32u4 has no USART1\n");
		return -1;
	}
	txen_was = avr_regbit_get(avr, u1->txen);
	avr_register_io_write(avr, u1->txen.reg, ucsrb_write, NULL);
	uint32_t flags = 0;   /* no POLL_SLEEP (usleep in the sim thread), no STDIO echo to our stdout */
	avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('1'), &flags);
	irq_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('1'), UART_IRQ_INPUT);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('1'), UART_IRQ_OUTPUT), on_tx, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('1'), UART_IRQ_OUT_XON), on_xon, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('1'), UART_IRQ_OUT_XOFF), on_xoff, NULL);
	return 0;
}

const char *uart_pty_name(void) { return name; }
int uart_fd(void) { return master; }
int uart_wants_write(void) { return ring_len(&tx) > 0; }

void uart_service(void)
{
	while (ring_len(&tx)) {
		size_t off = tx.tail % BUF_SIZE;
		size_t n = ring_len(&tx);
		if (n > BUF_SIZE - off)
			n = BUF_SIZE - off;
		ssize_t w = write(master, tx.b + off, n);
		if (w <= 0)
			break;      /* the pty is full (nobody reads): keep the bytes for later */
		tx.tail += (size_t)w;
	}
	while (ring_len(&rx) < BUF_SIZE) {
		size_t off = rx.head % BUF_SIZE;
		size_t n = BUF_SIZE - ring_len(&rx);
		if (n > BUF_SIZE - off)
			n = BUF_SIZE - off;
		ssize_t r = read(master, rx.b + off, n);
		if (r <= 0)
			break;
		rx.head += (size_t)r;
	}
	start_pump();
}

void uart_reset(void)
{
	/* the reset dropped our pump timer; bytes waiting in the pty keep waiting */
	pumping = 0;
	xoff = 0;
	txen_was = 0;       /* the reset zeroes UCSR1B before simavr's UART sets TXEN behind our back */
	start_pump();
}

void uart_report(char *buf, size_t n)
{
	snprintf(buf, n, "ok uart tx=%llu rx=%llu pending_tx=%zu pending_rx=%zu xoff=%d xoffs=%llu dropped=%llu baud=%u",
			(unsigned long long)n_tx, (unsigned long long)n_rx, ring_len(&tx), ring_len(&rx), xoff,
			(unsigned long long)n_xoff, (unsigned long long)n_dropped, baud());
}

void uart_close(void)
{
	if (link_path[0])
		unlink(link_path);
	if (master >= 0)
		close(master);
	if (slave >= 0)
		close(slave);
}
