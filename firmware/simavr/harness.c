/* Firmware-in-the-loop harness: runs the compiled relay firmware on simavr's ATmega2560 at 16 MHz, bridges
 * UART0 to a pseudo-terminal and measures the pulse width on every servo pin.
 *
 *   harness FIRMWARE.elf --pins A2,C6,C1,L0,A1,C5,C2,B3 [--link PATH] [--no-realtime]
 *
 * stdout (line-buffered):
 *   PTY <slave path>                       once, when the pty is ready (and --link PATH points at it)
 *   P <servo> <rise_us> <width_us>          each completed pulse on servo pin <servo> (simulated time, us)
 *   T <sim_us> <wall_us>                    once a second: simulated vs wall-clock time
 *   R <sim_us> <n>                          n bytes from the host handed to the UART (simulated time, us): at
 *                                           the simulated time of their wall-clock arrival, so that a
 *                                           simulation running behind the wall clock does not move them
 * The simulation is throttled to wall-clock time (the firmware's millis() and watchdog then match the host's
 * clock); if the host is slower than real time the T lines show it. SIGTERM/SIGINT end it.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <avr_ioport.h>
#include <avr_uart.h>

#define MAX_PINS 16
static avr_t *avr;
static int master_fd = -1;
static int xon = 1;
static avr_cycle_count_t rise[MAX_PINS];
static int n_pins = 0;
static volatile sig_atomic_t stop_flag = 0;

static void on_signal(int s) { (void)s; stop_flag = 1; }

static uint64_t wall_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000u + ts.tv_nsec / 1000;
}

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  uint8_t b = value & 0xFF;
  if (write(master_fd, &b, 1) < 0 && errno != EAGAIN) { /* nobody listening: drop, as a real UART would */ }
}
static void uart_xon(struct avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; (void)param; xon = 1; }
static void uart_xoff(struct avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; (void)param; xon = 0; }

static void pin_changed(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  int i = (int)(intptr_t)param;
  if (value) {
    rise[i] = avr->cycle;
  } else if (rise[i]) {
    double f = avr->frequency / 1e6;
    printf("P %d %.3f %.4f\n", i, rise[i] / f, (avr->cycle - rise[i]) / f);
  }
}

int main(int argc, char **argv) {
  const char *elf = NULL, *pins = NULL, *link_path = NULL;
  int realtime = 1;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--pins") && i + 1 < argc) pins = argv[++i];
    else if (!strcmp(argv[i], "--link") && i + 1 < argc) link_path = argv[++i];
    else if (!strcmp(argv[i], "--no-realtime")) realtime = 0;
    else elf = argv[i];
  }
  if (!elf || !pins) {
    fprintf(stderr, "usage: %s FIRMWARE.elf --pins A2,C6,... [--link PATH] [--no-realtime]\n", argv[0]);
    return 2;
  }
  setvbuf(stdout, NULL, _IOLBF, 0);
  signal(SIGTERM, on_signal);
  signal(SIGINT, on_signal);
  signal(SIGPIPE, SIG_IGN);

  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (elf_read_firmware(elf, &fw) != 0) { fprintf(stderr, "harness: cannot read firmware %s\n", elf); return 1; }
  strcpy(fw.mmcu, "atmega2560");
  fw.frequency = 16000000;
  avr = avr_make_mcu_by_name(fw.mmcu);
  if (!avr) { fprintf(stderr, "harness: simavr has no atmega2560\n"); return 1; }
  avr_init(avr);
  avr->log = 0;
  avr_load_firmware(avr, &fw);

  int slave_fd;
  char slave_name[256];
  if (openpty(&master_fd, &slave_fd, slave_name, NULL, NULL) < 0) { perror("openpty"); return 1; }
  struct termios tio;
  tcgetattr(slave_fd, &tio);
  cfmakeraw(&tio);
  tcsetattr(slave_fd, TCSANOW, &tio);
  fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);
  if (link_path) {
    unlink(link_path);
    if (symlink(slave_name, link_path) < 0) { perror("symlink"); return 1; }
  }

  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~AVR_UART_FLAG_STDIO;
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff, NULL);
  avr_irq_t *uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);

  for (const char *p = pins; *p && n_pins < MAX_PINS;) {
    char port = p[0];
    int bit = p[1] - '0';
    if (port < 'A' || port > 'L' || bit < 0 || bit > 7) { fprintf(stderr, "harness: bad pin spec at '%s'\n", p); return 2; }
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), bit), pin_changed, (void *)(intptr_t)n_pins);
    n_pins++;
    p += 2;
    if (*p == ',') p++;
  }

  printf("PTY %s\n", slave_name);
  uint64_t t0 = wall_us(), next_report = 1000000;
  uint8_t inbuf[256];
  int in_n = 0, in_pos = 0, in_said = 0;
  uint64_t in_due = 0;
  unsigned long iter = 0;
  while (!stop_flag) {
    int st = avr_run(avr);
    if (st == cpu_Done || st == cpu_Crashed) { fprintf(stderr, "harness: cpu stopped (%d)\n", st); break; }
    if ((++iter & 511) == 0) {
      uint64_t sim = avr->cycle / (avr->frequency / 1000000);
      if (in_pos == in_n) {
        ssize_t r = read(master_fd, inbuf, sizeof(inbuf));
        in_n = r > 0 ? (int)r : 0;
        in_pos = 0;
        in_due = wall_us() - t0;  // the host's bytes enter the UART at the simulated time they arrived
        in_said = 0;
      }
      if (in_pos < in_n && sim >= in_due) {  // a simulation behind the wall clock catches up first
        if (!in_said) printf("R %.3f %d\n", avr->cycle / (avr->frequency / 1e6), in_n);
        in_said = 1;
        while (in_pos < in_n && xon) avr_raise_irq(uart_in, inbuf[in_pos++]);
      }
      uint64_t wall = wall_us() - t0;
      if (realtime && sim > wall + 500) usleep((useconds_t)(sim - wall));
      if (sim >= next_report) {
        printf("T %llu %llu\n", (unsigned long long)sim, (unsigned long long)wall);
        next_report += 1000000;
      }
    }
  }
  if (link_path) unlink(link_path);
  close(slave_fd);
  close(master_fd);
  return 0;
}
