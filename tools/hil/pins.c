/* pins.c: Arduino pin numbers of the 32U4 Leonardo/Yún variant mapped to port/bit (a chip fact:
 * variants/leonardo/pins_arduino.h, digital_pin_to_port_PGM / _bit_mask_PGM). */
#include "rig.h"
#include <avr_ioport.h>

static const struct { char port; uint8_t bit; } leonardo[] = {
	{'D', 2}, {'D', 3}, {'D', 1}, {'D', 0}, {'D', 4}, {'C', 6}, {'D', 7}, {'E', 6},   /* D0-D7 */
	{'B', 4}, {'B', 5}, {'B', 6}, {'B', 7}, {'D', 6}, {'C', 7},                       /* D8-D13 */
	{'B', 3}, {'B', 1}, {'B', 2}, {'B', 0},                                           /* D14-D17 */
	{'F', 7}, {'F', 6}, {'F', 5}, {'F', 4}, {'F', 1}, {'F', 0},                       /* D18-D23 = A0-A5 */
	{'D', 4}, {'D', 7}, {'B', 4}, {'B', 5}, {'B', 6}, {'D', 6}, {'D', 5},             /* D24-D30 */
};

/* data-space addresses of PINx/DDRx/PORTx on the 32U4 */
static int port_base(char port)
{
	switch (port) {
	case 'B': return 0x23;
	case 'C': return 0x26;
	case 'D': return 0x29;
	case 'E': return 0x2C;
	case 'F': return 0x2F;
	default: return -1;
	}
}

int pin_from_arduino(int arduino_pin, rig_pin_t *out)
{
	if (arduino_pin < 0 || arduino_pin >= (int)(sizeof leonardo / sizeof leonardo[0]))
		return -1;
	out->port = leonardo[arduino_pin].port;
	out->bit = leonardo[arduino_pin].bit;
	out->irq = NULL;
	return 0;
}

void pin_attach(avr_t *avr, rig_pin_t *p)
{
	p->irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(p->port), p->bit);
}

int pin_is_output(avr_t *avr, const rig_pin_t *p)
{
	int b = port_base(p->port);
	return (avr->data[b + 1] >> p->bit) & 1;
}

int pin_level(avr_t *avr, const rig_pin_t *p)
{
	int b = port_base(p->port);
	int ddr = (avr->data[b + 1] >> p->bit) & 1;
	int port = (avr->data[b + 2] >> p->bit) & 1;
	if (ddr)
		return port;
	/* input: PORT bit = internal pull-up; without it nothing defines the level */
	return port ? LEVEL_HIGH : LEVEL_FLOAT;
}
