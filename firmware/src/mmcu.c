/* The simavr metadata section: the part and its clock, so the harness needs no flags. Ignored
 * by avrdude (the .mmcu section is not in the .hex). */
#include <avr/io.h>
#include "avr_mcu_section.h"
AVR_MCU(16000000, "atmega328p");
