/* Run an AVR firmware image in simavr with its UARTs on terminals, in real time.
 *
 *   bp_simavr IMAGE.elf [--mcu atmega328p] [--freq 16000000] [--link PATH] [--seconds S]
 *             [--baud 115200] [--uart1 DEVICE] [--profile C0 [--profile C1]]
 *   bp_simavr [IMAGE.elf] --bootloader optiboot_atmega328.hex [--reset-on-open] ...
 *
 * UART0 goes to a new pseudo-terminal: it prints "pty PATH" once the terminal exists
 * (PATH is --link, a symlink, when given). --uart1 DEVICE connects UART1 (a Mega 2560's
 * Serial1) to an existing terminal, e.g. the slave end of a device stand-in's pty. Bytes
 * are bridged both ways at --baud (one received byte every 10 bit times, only while the
 * UART's receive FIFO has room) and the simulated clock is kept at wall time, so the
 * firmware's micros() and its 250 ms watchdog mean what they mean on a board. At exit it
 * prints the simulated time and the cycle count.
 *
 * --bootloader HEX puts a bootloader (Debian's Optiboot, from arduino-core-avr) at its address
 * and starts there, as a board does with its BOOTRST fuse after a reset, with EXTRF set in MCUSR
 * (the external reset that DTR causes), so the bootloader waits for avrdude before it starts
 * the application; without IMAGE the application flash is blank until avrdude writes it.
 * --reset-on-open resets the chip whenever a program opens the terminal, as an Uno's DTR
 * auto-reset does when the USB serial port is opened (a pty has no DTR line; its master sees
 * the slave side go from closed to open). */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_ioport.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_hex.h>
#include <simavr/sim_irq.h>

static volatile sig_atomic_t stop = 0;

/* One UART and the terminal it talks to. */
struct bridge {
  char uart;
  int fd;
  volatile int xoff;
  avr_irq_t* in;
  uint8_t pending[256];
  int n_pending, i_pending;
  avr_cycle_count_t next_rx;
};
#define MAX_BRIDGES 2
static struct bridge bridges[MAX_BRIDGES];
static int n_bridges = 0;

static void on_uart_out(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  struct bridge* b = (struct bridge*)param;
  uint8_t byte = (uint8_t)value;
  if (write(b->fd, &byte, 1) < 0 && errno != EAGAIN && errno != EIO) perror("write");
}
static void on_xon(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)value;
  ((struct bridge*)param)->xoff = 0;
}
static void on_xoff(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq; (void)value;
  ((struct bridge*)param)->xoff = 1;
}

static void make_raw(int fd) {
  struct termios tio;
  if (tcgetattr(fd, &tio) == 0) {
    cfmakeraw(&tio);
    tcsetattr(fd, TCSANOW, &tio);
  }
}

/* Wire UART `uart` to `fd`: its output to the fd, the fd's bytes (paced) to its input. */
static int attach(avr_t* avr, char uart, int fd) {
  struct bridge* b = &bridges[n_bridges];
  memset(b, 0, sizeof(*b));
  b->uart = uart;
  b->fd = fd;
  uint32_t flags = 0;
  if (avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS(uart), &flags) != 0) return -1;
  flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);  /* no console echo, no sleeps */
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS(uart), &flags);
  uint32_t irq = AVR_IOCTL_UART_GETIRQ(uart);
  avr_irq_t* out = avr_io_getirq(avr, irq, UART_IRQ_OUTPUT);
  b->in = avr_io_getirq(avr, irq, UART_IRQ_INPUT);
  if (!out || !b->in) return -1;
  avr_irq_register_notify(out, on_uart_out, b);
  avr_irq_register_notify(avr_io_getirq(avr, irq, UART_IRQ_OUT_XON), on_xon, b);
  avr_irq_register_notify(avr_io_getirq(avr, irq, UART_IRQ_OUT_XOFF), on_xoff, b);
  ++n_bridges;
  return 0;
}

/* --profile PORTBIT (repeatable, up to 4): time the high pulses of a pin; the profile build of
 * the firmware raises A0 (C0) in its step ISR and A1 (C1) while its main loop polls the core. */
#define MAX_PROF 4
static avr_t* g_avr = NULL;
struct prof {
  char port;
  int bit;
  avr_cycle_count_t rise, sum, max, first, last;
  unsigned long n;
};
static struct prof profs[MAX_PROF];
static int n_profs = 0;
static void on_profile_pin(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  struct prof* p = (struct prof*)param;
  if (value) {
    p->rise = g_avr->cycle;
    if (!p->first) p->first = p->rise;
    p->last = p->rise;
  } else if (p->rise) {
    avr_cycle_count_t d = g_avr->cycle - p->rise;
    p->sum += d;
    if (d > p->max) p->max = d;
    ++p->n;
  }
}

static void on_signal(int sig) {
  (void)sig;
  stop = 1;
}

/* MCUSR (data address 0x54 on the ATmega328P and ATmega2560) and its external-reset flag. */
#define MCUSR_ADDR 0x54
#define EXTRF_BIT 1

/* The stack pointer as the hardware sets it on every reset (RAMEND); Optiboot relies on it, and
 * simavr leaves it alone on a reset. */
static void reset_stack(avr_t* avr) {
  avr->data[R_SPL] = (uint8_t)(avr->ramend & 0xff);
  avr->data[R_SPH] = (uint8_t)(avr->ramend >> 8);
}

/* A reset as the reset pin causes it: the bootloader (if any) runs and sees EXTRF. */
static void external_reset(avr_t* avr) {
  avr_reset(avr);
  reset_stack(avr);
  avr->data[MCUSR_ADDR] |= (uint8_t)(1u << EXTRF_BIT);
}

/* Load an Intel HEX bootloader into flash; returns its lowest address (the reset vector) or -1.
 * Our own reader: simavr's refuses the start-address record (type 03) that Optiboot's files end with. */
static long load_bootloader(avr_t* avr, const char* path) {
  FILE* f = fopen(path, "r");
  if (!f) return -1;
  char line[600];
  long start = -1;
  uint32_t upper = 0;  /* from extended segment (02) or linear (04) address records */
  while (fgets(line, sizeof line, f)) {
    unsigned n, addr, type;
    if (line[0] != ':' || sscanf(line + 1, "%2x%4x%2x", &n, &addr, &type) != 3) continue;
    if (strlen(line) < 11 + 2 * n) goto bad;
    uint8_t bytes[256];
    unsigned sum = n + (addr >> 8) + (addr & 0xff) + type;
    for (unsigned i = 0; i <= n; ++i) {
      unsigned v;
      if (sscanf(line + 9 + 2 * i, "%2x", &v) != 1) goto bad;
      if (i < n) bytes[i] = (uint8_t)v;
      sum += v;
    }
    if (sum & 0xff) goto bad;  /* checksum */
    if (type == 0) {
      const uint32_t at = upper + addr;
      if (at + n > avr->flashend + 1) goto bad;
      memcpy(avr->flash + at, bytes, n);
      if (start < 0 || (long)at < start) start = (long)at;
    } else if (type == 1) {
      break;
    } else if (type == 2 && n == 2) {
      upper = (uint32_t)((bytes[0] << 8) | bytes[1]) << 4;
    } else if (type == 4 && n == 2) {
      upper = (uint32_t)((bytes[0] << 8) | bytes[1]) << 16;
    }  /* 03 and 05 (start addresses) mean nothing to a reset vector */
  }
  fclose(f);
  return start;
bad:
  fclose(f);
  return -1;
}

/* Whether some program has the pty's slave side open (the master sees POLLHUP while none has). */
static int slave_open(int master_fd) {
  struct pollfd p = {master_fd, POLLIN, 0};
  if (poll(&p, 1, 0) < 0) return 0;
  return !(p.revents & POLLHUP);
}

static double wall(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* A whole decimal number in [lo, hi], or a one-line complaint and exit 2. */
static unsigned long whole(const char* opt, const char* text, unsigned long lo, unsigned long hi) {
  char* end = NULL;
  errno = 0;
  unsigned long v = strtoul(text, &end, 10);
  if (errno || end == text || *end || text[0] == '-' || v < lo || v > hi) {
    fprintf(stderr, "bp_simavr: %s %s: expected a whole number in [%lu, %lu]\n", opt, text, lo, hi);
    exit(2);
  }
  return v;
}

int main(int argc, char** argv) {
  const char* image = NULL;
  const char* mcu = "atmega328p";
  const char* link = NULL;
  unsigned long freq = 16000000UL;
  double seconds = 0;
  unsigned long baud = 115200UL;
  const char* uart1 = NULL;
  const char* bootloader = NULL;
  int reset_on_open = 0;
  const char* usage = "usage: bp_simavr IMAGE.elf [--mcu atmega328p|atmega2560] [--freq 16000000] "
                      "[--link PATH] [--seconds S] [--baud 115200] [--uart1 DEVICE] [--profile C0] "
                      "[--bootloader HEX] [--reset-on-open]\n";
  for (int i = 1; i < argc; ++i) {
    const int has_value = i + 1 < argc;
    if (!strcmp(argv[i], "--mcu") && has_value) mcu = argv[++i];
    else if (!strcmp(argv[i], "--freq") && has_value) freq = whole("--freq", argv[++i], 1000, 100000000);
    else if (!strcmp(argv[i], "--link") && has_value) link = argv[++i];
    else if (!strcmp(argv[i], "--seconds") && has_value) seconds = atof(argv[++i]);
    else if (!strcmp(argv[i], "--baud") && has_value) baud = whole("--baud", argv[++i], 300, 2000000);
    else if (!strcmp(argv[i], "--uart1") && has_value) uart1 = argv[++i];
    else if (!strcmp(argv[i], "--bootloader") && has_value) bootloader = argv[++i];
    else if (!strcmp(argv[i], "--reset-on-open")) reset_on_open = 1;
    else if (!strcmp(argv[i], "--profile") && has_value && n_profs < MAX_PROF) {
      ++i;
      profs[n_profs].port = argv[i][0];
      profs[n_profs].bit = atoi(argv[i] + 1);
      ++n_profs;
    }
    else if (!strncmp(argv[i], "--", 2)) {
      fprintf(stderr, "bp_simavr: %s: unknown option or missing value\n%s", argv[i], usage);
      return 2;
    }
    else image = argv[i];
  }
  if (!image && !bootloader) {
    fputs(usage, stderr);
    return 2;
  }
  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (image && elf_read_firmware(image, &fw) != 0) {
    fprintf(stderr, "bp_simavr: cannot read %s\n", image);
    return 2;
  }
  avr_t* avr = avr_make_mcu_by_name(mcu);
  if (!avr) {
    fprintf(stderr, "bp_simavr: unknown mcu %s\n", mcu);
    return 2;
  }
  avr_init(avr);
  fw.frequency = (uint32_t)freq;
  strncpy(fw.mmcu, mcu, sizeof(fw.mmcu) - 1);
  if (image) avr_load_firmware(avr, &fw);
  avr->frequency = (uint32_t)freq;
  avr->log = LOG_ERROR;
  if (bootloader) {
    long boot = load_bootloader(avr, bootloader);
    if (boot < 0) {
      fprintf(stderr, "bp_simavr: --bootloader %s: not an Intel HEX file that fits the %s (flash 0x%x bytes)\n", bootloader, mcu, (unsigned)avr->flashend + 1);
      return 2;
    }
    avr->codeend = avr->flashend;  /* avrdude may write anywhere below the bootloader */
    avr->reset_pc = (avr_flashaddr_t)boot;
    external_reset(avr);
  }

  int master_fd = posix_openpt(O_RDWR | O_NOCTTY);
  if (master_fd < 0 || grantpt(master_fd) || unlockpt(master_fd)) {
    perror("bp_simavr: pty");
    return 2;
  }
  const char* slave = ptsname(master_fd);
  int sfd = open(slave, O_RDWR | O_NOCTTY);
  if (sfd >= 0) {
    make_raw(sfd);
    close(sfd);
  }
  fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);
  if (attach(avr, '0', master_fd) != 0) {
    fprintf(stderr, "bp_simavr: %s has no UART0\n", mcu);
    return 2;
  }
  if (uart1) {
    int fd = open(uart1, O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (fd < 0) {
      fprintf(stderr, "bp_simavr: --uart1 %s: %s\n", uart1, strerror(errno));
      return 2;
    }
    make_raw(fd);
    if (attach(avr, '1', fd) != 0) {
      fprintf(stderr, "bp_simavr: %s has no UART1 (--uart1 needs e.g. --mcu atmega2560)\n", mcu);
      return 2;
    }
  }
  const char* shown = slave;
  if (link) {
    unlink(link);
    if (symlink(slave, link) != 0) {
      perror("bp_simavr: symlink");
      return 2;
    }
    shown = link;
  }
  printf("pty %s\n", shown);
  fflush(stdout);

  g_avr = avr;
  for (int k = 0; k < n_profs; ++k) {
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(profs[k].port), profs[k].bit),
                            on_profile_pin, &profs[k]);
  }
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);

  const avr_cycle_count_t byte_cycles = freq / (baud / 10);  /* 10 bits per byte, 8N1 */
  const double t0 = wall();
  int state = cpu_Running;
  int was_open = slave_open(master_fd);
  /* Simulated time across resets (a reset may restart simavr's cycle counter). */
  avr_cycle_count_t base_cycles = 0, last_cycle = avr->cycle;
  unsigned long resets = 0;
  while (!stop && state != cpu_Done && state != cpu_Crashed) {
    if (reset_on_open) {
      const int open_now = slave_open(master_fd);
      if (open_now && !was_open) {
        external_reset(avr);
        ++resets;
      }
      was_open = open_now;
    }
    if (avr->cycle < last_cycle) {  /* a reset (ours, or the watchdog's) restarted the count */
      base_cycles += last_cycle;
      for (int j = 0; j < n_bridges; ++j) bridges[j].next_rx = avr->cycle;
    }
    for (int k = 0; k < 2000 && state != cpu_Done && state != cpu_Crashed; ++k) {
      if (bootloader && avr->pc == avr->reset_pc) reset_stack(avr);  /* after any reset, e.g. the watchdog's */
      state = avr_run(avr);
      for (int j = 0; j < n_bridges; ++j) {
        struct bridge* b = &bridges[j];
        if (b->i_pending < b->n_pending && avr->cycle >= b->next_rx && !b->xoff) {
          avr_raise_irq(b->in, b->pending[b->i_pending++]);
          b->next_rx = avr->cycle + byte_cycles;
        }
      }
    }
    for (int j = 0; j < n_bridges; ++j) {
      struct bridge* b = &bridges[j];
      if (b->i_pending >= b->n_pending) {
        ssize_t r = read(b->fd, b->pending, sizeof(b->pending));
        b->n_pending = r > 0 ? (int)r : 0;
        b->i_pending = 0;
      }
    }
    last_cycle = avr->cycle;
    const double sim_t = (double)(base_cycles + avr->cycle) / (double)freq;
    if (seconds > 0 && sim_t >= seconds) break;
    const double ahead = sim_t - (wall() - t0);
    if (ahead > 0.001) usleep((useconds_t)(ahead * 1e6));
  }
  const double sim_t = (double)(base_cycles + avr->cycle) / (double)freq;
  fprintf(stderr, "bp_simavr: %.3f s simulated in %.3f s wall, %llu cycles, state %d\n", sim_t,
          wall() - t0, (unsigned long long)(base_cycles + avr->cycle), state);
  if (reset_on_open) fprintf(stderr, "bp_simavr: %lu resets by a program opening the port\n", resets);
  for (int k = 0; k < n_profs; ++k) {
    const struct prof* p = &profs[k];
    if (p->n < 2) continue;
    fprintf(stderr, "bp_simavr: profile %c%d: %lu pulses, mean %.1f cycles, max %llu cycles, "
            "period %.1f cycles\n", p->port, p->bit, p->n, (double)p->sum / p->n,
            (unsigned long long)p->max, (double)(p->last - p->first) / (p->n - 1));
  }
  if (link) unlink(link);
  return state == cpu_Crashed ? 1 : 0;
}
