/* twi_fix.c: two corrections to simavr 1.6's TWI so that a polled driver sees what a real 32U4 shows.
 * NOTE: both are simavr 1.6 bugs, fixed upstream later (avr_twi.c):
 *  1. TWINT is declared sticky and writing 1 to it never clears it, so a driver that polls TWINT
 *     sees every step complete at once. Here a write of TWINT=1 clears it, as the datasheet says.
 *  2. SLA+W is reported as a data byte (0x28/0x30, because TWDR was just written) instead of
 *     TW_MT_SLA_ACK/NACK (0x18/0x20). Here the status after an SLA+W is corrected. */
#include "rig.h"
#include <avr_twi.h>

#define TWCR_ADDR 0xBC
#define TWSR_ADDR 0xB9
#define TWINT_BIT 0x80

static avr_t *avr;
static int sla_w_pending;        /* an SLA+W went out; the next status set is its status */

static void twcr_write(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
	(void)addr; (void)param;
	/* runs after simavr's own TWCR handler (shared-register muxer, registration order) */
	if (v & TWINT_BIT)
		a->data[TWCR_ADDR] &= (uint8_t)~TWINT_BIT;
}

static void twi_out(avr_irq_t *i, uint32_t value, void *param)
{
	(void)i; (void)param;
	avr_twi_msg_irq_t m;
	m.u.v = value;
	if (m.u.twi.msg & TWI_COND_START)
		sla_w_pending = !(m.u.twi.addr & 1);
}

static void twi_status(avr_irq_t *i, uint32_t value, void *param)
{
	(void)i; (void)param;
	if (!sla_w_pending)
		return;
	sla_w_pending = 0;
	uint8_t fixed = value == 0x28 ? 0x18 : value == 0x30 ? 0x20 : 0;
	if (fixed)
		avr->data[TWSR_ADDR] = (uint8_t)((avr->data[TWSR_ADDR] & 0x07) | fixed);
}

void twi_fix_init(avr_t *a)
{
	avr = a;
	avr_register_io_write(avr, TWCR_ADDR, twcr_write, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_out, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_STATUS), twi_status, NULL);
}

void twi_fix_reset(void)
{
	sla_w_pending = 0;
}
