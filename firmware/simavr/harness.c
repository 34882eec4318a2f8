/* Firmware-in-the-loop harness: runs the compiled relay firmware on simavr's ATmega2560 at 16 MHz, bridges
 * UART0 to a pseudo-terminal and measures the pulse width on every servo pin.
 *
 *   harness FIRMWARE.elf --pins A2,C6,C1,L0,A1,C5,C2,B3 [--link PATH] [--no-realtime]
 *           [--schedule FILE] [--until US]
 *
 * --schedule FILE: the host's bytes come from FILE, not the pty: one line per chunk, "<sim_us> <hex bytes>",
 * in order of time, each handed to the UART at that simulated time (the firmware's behaviour for designed
 * arrival times, whatever the machine's load); with --no-realtime the simulation runs as fast as it can.
 * --until US: end when the simulated clock reaches US (a last T line first).
 *
 * stdout (line-buffered):
 *   PTY <slave path>                       once, when the pty is ready (and --link PATH points at it)
 *   P <servo> <rise_us> <width_us>          each completed pulse on servo pin <servo> (simulated time, us)
 *   T <sim_us> <wall_us>                    once a second: simulated vs wall-clock time
 *   R <sim_us> <n>                          n bytes from the host handed to the UART (simulated time, us): at
 *                                           the simulated time of their wall-clock arrival, so that a
 *                                           simulation running behind the wall clock does not move them
 *   O <sim_us> <hex>                        bytes the firmware sent, one line per burst (simulated time of its
 *                                           first byte)
 * The simulation is throttled to wall-clock time (the firmware's millis() and watchdog then match the host's
 * clock); if the host is slower than real time the T lines show it. A reader thread takes the host's bytes
 * off the pty as they come and stamps each chunk with its wall-clock arrival, so that a simulation that falls
 * behind (a loaded machine) still hands every chunk to the UART at the simulated time it arrived, not batched
 * with the chunks after it. SIGTERM/SIGINT end it.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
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
static uint64_t t0;

/* the host's bytes, in chunks stamped with the simulated time they are due at the UART: filled by the pty
 * reader thread (wall-clock arrival) or from a --schedule file, taken by the simulation loop */
typedef struct { uint64_t due; int n; uint8_t b[256]; } chunk_t;
#define QN 1024
static chunk_t queue[QN];
static int q_head = 0, q_tail = 0;  // q_head: next to take; q_tail: next to fill
static pthread_mutex_t q_mutex = PTHREAD_MUTEX_INITIALIZER;
static chunk_t *schedule = NULL;
static int n_sched = 0, i_sched = 0;

/* bytes the firmware sent, printed as O lines from the simulation loop */
static uint8_t obuf[512];
static int o_n = 0;
static double o_t = 0, o_last = 0;

static void on_signal(int s) { (void)s; stop_flag = 1; }

static uint64_t wall_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000u + ts.tv_nsec / 1000;
}

static void flush_out(void) {
  if (!o_n) return;
  char line[2 * sizeof(obuf) + 64];
  int k = snprintf(line, sizeof(line), "O %.3f ", o_t);
  for (int i = 0; i < o_n; i++) k += snprintf(line + k, sizeof(line) - k, "%02x", obuf[i]);
  puts(line);
  o_n = 0;
}

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  uint8_t b = value & 0xFF;
  if (write(master_fd, &b, 1) < 0 && errno != EAGAIN) { /* nobody listening: drop, as a real UART would */ }
  if (o_n == (int)sizeof(obuf)) flush_out();
  o_last = avr->cycle / (avr->frequency / 1e6);
  if (!o_n) o_t = o_last;
  obuf[o_n++] = b;
}

static void *pty_reader(void *arg) {  // the host's bytes, stamped at their wall-clock arrival
  (void)arg;
  while (!stop_flag) {
    struct pollfd pf = {master_fd, POLLIN, 0};
    int r = poll(&pf, 1, 50);
    if (r <= 0 || !(pf.revents & POLLIN)) {
      if (r > 0) usleep(1000);  // POLLHUP: no host has the pty open
      continue;
    }
    pthread_mutex_lock(&q_mutex);
    int full = (q_tail + 1) % QN == q_head;
    pthread_mutex_unlock(&q_mutex);
    if (full) { usleep(1000); continue; }  // the pty holds the rest meanwhile
    chunk_t *c = &queue[q_tail];
    ssize_t n = read(master_fd, c->b, sizeof(c->b));
    if (n <= 0) { usleep(1000); continue; }
    c->n = (int)n;
    c->due = wall_us() - t0;
    pthread_mutex_lock(&q_mutex);
    q_tail = (q_tail + 1) % QN;
    pthread_mutex_unlock(&q_mutex);
  }
  return NULL;
}

static chunk_t *next_chunk(void) {  // the oldest chunk not yet taken, or NULL
  if (schedule) return i_sched < n_sched ? &schedule[i_sched] : NULL;
  pthread_mutex_lock(&q_mutex);
  chunk_t *c = q_head == q_tail ? NULL : &queue[q_head];
  pthread_mutex_unlock(&q_mutex);
  return c;
}

static void take_chunk(void) {
  if (schedule) { i_sched++; return; }
  pthread_mutex_lock(&q_mutex);
  q_head = (q_head + 1) % QN;
  pthread_mutex_unlock(&q_mutex);
}

static int load_schedule(const char *path) {
  FILE *f = fopen(path, "r");
  if (!f) { fprintf(stderr, "harness: cannot read schedule %s\n", path); return -1; }
  int cap = 1024;
  schedule = malloc(cap * sizeof(chunk_t));
  char line[1024];
  int lineno = 0;
  uint64_t last = 0;
  while (fgets(line, sizeof(line), f)) {
    lineno++;
    unsigned long long due;
    char hex[600];
    if (sscanf(line, "%llu %599s", &due, hex) != 2) continue;
    size_t len = strlen(hex);
    if (len % 2 || len / 2 > sizeof(schedule[0].b) || due < last) {
      fprintf(stderr, "harness: %s line %d: want '<sim_us> <hex bytes>' (at most 256 bytes, times in order)\n",
              path, lineno);
      fclose(f);
      return -1;
    }
    if (n_sched == cap) schedule = realloc(schedule, (cap *= 2) * sizeof(chunk_t));
    chunk_t *c = &schedule[n_sched++];
    c->due = last = due;
    c->n = (int)(len / 2);
    for (int i = 0; i < c->n; i++) { unsigned v; sscanf(hex + 2 * i, "%2x", &v); c->b[i] = (uint8_t)v; }
  }
  fclose(f);
  return 0;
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
  const char *elf = NULL, *pins = NULL, *link_path = NULL, *sched_path = NULL;
  int realtime = 1;
  unsigned long long until = 0;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--pins") && i + 1 < argc) pins = argv[++i];
    else if (!strcmp(argv[i], "--link") && i + 1 < argc) link_path = argv[++i];
    else if (!strcmp(argv[i], "--no-realtime")) realtime = 0;
    else if (!strcmp(argv[i], "--schedule") && i + 1 < argc) sched_path = argv[++i];
    else if (!strcmp(argv[i], "--until") && i + 1 < argc) until = strtoull(argv[++i], NULL, 10);
    else elf = argv[i];
  }
  if (!elf || !pins) {
    fprintf(stderr, "usage: %s FIRMWARE.elf --pins A2,C6,... [--link PATH] [--no-realtime] [--schedule FILE] [--until US]\n", argv[0]);
    return 2;
  }
  setvbuf(stdout, NULL, _IOLBF, 0);
  signal(SIGTERM, on_signal);
  signal(SIGINT, on_signal);
  signal(SIGPIPE, SIG_IGN);

  if (sched_path && load_schedule(sched_path) != 0) return 2;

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
  t0 = wall_us();
  uint64_t next_report = 1000000;
  pthread_t reader;
  if (!schedule && pthread_create(&reader, NULL, pty_reader, NULL) != 0) { perror("pthread_create"); return 1; }
  int in_pos = 0;
  unsigned long iter = 0;
  while (!stop_flag) {
    int st = avr_run(avr);
    if (st == cpu_Done || st == cpu_Crashed) { fprintf(stderr, "harness: cpu stopped (%d)\n", st); break; }
    if ((++iter & 511) == 0) {
      uint64_t sim = avr->cycle / (avr->frequency / 1000000);
      chunk_t *c = next_chunk();
      // a chunk enters the UART at the simulated time it arrived (a simulation behind the wall clock catches
      // up first), whole unless the UART holds the line off (xoff), and the next one no earlier than its own
      if (c && sim >= c->due) {
        if (in_pos == 0) printf("R %.3f %d\n", avr->cycle / (avr->frequency / 1e6), c->n);
        while (in_pos < c->n && xon) avr_raise_irq(uart_in, c->b[in_pos++]);
        if (in_pos == c->n) { take_chunk(); in_pos = 0; }
      }
      if (o_n && avr->cycle / (avr->frequency / 1e6) > o_last + 300) flush_out();  // a pause: one line per burst
      uint64_t wall = wall_us() - t0;
      if (realtime && sim > wall + 500) usleep((useconds_t)(sim - wall));
      if (sim >= next_report || (until && sim >= until)) {
        printf("T %llu %llu\n", (unsigned long long)sim, (unsigned long long)wall);
        next_report += 1000000;
        if (until && sim >= until) break;
      }
    }
  }
  stop_flag = 1;
  if (!schedule) pthread_join(reader, NULL);
  if (link_path) unlink(link_path);
  close(slave_fd);
  close(master_fd);
  return 0;
}
