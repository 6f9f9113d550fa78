// paintscan-sim: the real paintscan firmware under simavr, with the rig's
// pins modelled and a control channel for tests. Everything it reports about
// the rig is SIMULATED. Usage: paintscan-sim --help.
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <libgen.h>
#include <limits.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <time.h>
#include <unistd.h>

#include "avr_extint.h"
#include "sim.h"
#include "sim_elf.h"
#include "sim_time.h"

enum { BURST_CYCLES = 1600 };        // 100 us of simulated time between polls
enum { REG_UCSR0B = 0xC1, UCSR0B_RXEN0 = 1 << 4 }; // ATmega2560 USART0
static const int64_t MAX_LAG_NS = 50000000; // re-base pacing when this far behind
static const int64_t MIN_SLEEP_NS = 200000;

// simavr's reset callback carries only the avr_t, so the harness instance it
// belongs to is kept here (one per process).
static sim_t *the_sim;
static volatile sig_atomic_t got_signal;
static int reset_seen;

static void on_signal(int sig) { got_signal = sig; }

static void on_mcu_reset(struct avr_t *avr)
{
	if (the_sim->mcu_reset)
		the_sim->mcu_reset(avr);
	reset_seen = 1;
}

// Runs after any reset (ours or the firmware's watchdog) once avr_reset returned.
static void after_reset(sim_t *s)
{
	reset_seen = 0;
	s->boot_cycle = s->avr->cycle;
	s->resets++;
	rig_after_reset(&s->rig);
	lights_after_reset(&s->lights);
}

void sim_reset(sim_t *s)
{
	avr_reset(s->avr);
	avr_regbit_set(s->avr, s->avr->reset_flags.extrf); // the reset button is EXTRF
	s->avr->state = cpu_Running;
	after_reset(s);
}

// Pacing is done by the main loop, so simavr must not usleep() in sleep mode.
static void no_sleep(avr_t *avr, avr_cycle_count_t howlong)
{
	(void)avr;
	(void)howlong;
}

static int64_t ns_between(const struct timespec *a, const struct timespec *b)
{
	return (int64_t)(b->tv_sec - a->tv_sec) * 1000000000LL + (b->tv_nsec - a->tv_nsec);
}

static void usage(FILE *f)
{
	fprintf(f,
	        "usage: paintscan-sim [--elf PATH] [--pty PATH] [--control PATH] [--speed N]\n"
	        "                     [--start-x-um N] [--start-y-um N] [--start-pol-deg D]\n"
	        "                     [--travel-x-um N] [--travel-y-um N] [--exit-with-parent]\n"
	        "Runs the firmware ELF on a simulated ATmega2560 at 16 MHz; UART0 is a pty\n"
	        "linked at --pty, the control channel (docs/emulator-control.md) listens on\n"
	        "--control. --speed 1 (default) paces simulated time to the wall clock,\n"
	        "N runs N times faster, 0 runs unthrottled. Prints 'READY pty=... control=...'.\n"
	        "--exit-with-parent stops the harness when the process that started it dies.\n"
	        "Default ELF: firmware/build/paintscan.elf next to this program's folder.\n");
}

static int parse_double(const char *s, double *out)
{
	char *end;
	errno = 0;
	*out = strtod(s, &end);
	return (errno || end == s || *end) ? -1 : 0;
}

static void default_elf(char *out, size_t n)
{
	char exe[PATH_MAX];
	ssize_t r = readlink("/proc/self/exe", exe, sizeof(exe) - 1);
	if (r <= 0) {
		snprintf(out, n, "../build/paintscan.elf");
		return;
	}
	exe[r] = 0;
	// <repo>/firmware/sim/build/paintscan-sim -> <repo>/firmware/build/paintscan.elf
	snprintf(out, n, "%s/../../build/paintscan.elf", dirname(exe));
}

int main(int argc, char **argv)
{
	static sim_t sim;
	sim_t *s = &sim;
	the_sim = s;
	rig_config rc = {.start_x_um = 200000, .start_y_um = 200000, .start_pol_deg = 137.0,
	                 .travel_x_um = 1320000, .travel_y_um = 1320000, .overtravel_um = 3000};
	char control_path[256] = "";
	s->speed = 1.0;
	default_elf(s->elf_path, sizeof(s->elf_path));
	snprintf(s->pty_path, sizeof(s->pty_path), "/tmp/paintscan-sim-%d.pty", (int)getpid());
	snprintf(control_path, sizeof(control_path), "/tmp/paintscan-sim-%d.sock", (int)getpid());

	static const struct option opts[] = {
	    {"elf", required_argument, 0, 'e'},         {"pty", required_argument, 0, 'p'},
	    {"control", required_argument, 0, 'c'},     {"speed", required_argument, 0, 's'},
	    {"start-x-um", required_argument, 0, 'X'},  {"start-y-um", required_argument, 0, 'Y'},
	    {"start-pol-deg", required_argument, 0, 'P'}, {"travel-x-um", required_argument, 0, 'x'},
	    {"travel-y-um", required_argument, 0, 'y'}, {"help", no_argument, 0, 'h'},
	    {"exit-with-parent", no_argument, 0, 'q'},
	    {0, 0, 0, 0}};
	int o;
	while ((o = getopt_long(argc, argv, "h", opts, NULL)) != -1) {
		double v = 0;
		char *dst = NULL;
		size_t dn = 0;
		switch (o) {
		case 'e': dst = s->elf_path; dn = sizeof(s->elf_path); break;
		case 'p': dst = s->pty_path; dn = sizeof(s->pty_path); break;
		case 'c': dst = control_path; dn = sizeof(control_path); break;
		case 'h': usage(stdout); return 0;
		case 'q':
			// A test runner killed hard must not leave a simulator spinning.
			prctl(PR_SET_PDEATHSIG, SIGTERM);
			if (getppid() == 1)
				return 0; // the parent is already gone
			continue;
		case 's': case 'X': case 'Y': case 'P': case 'x': case 'y':
			if (parse_double(optarg, &v) || (o == 's' && v < 0)) {
				fprintf(stderr, "paintscan-sim: bad number '%s'\n", optarg);
				return 2;
			}
			break;
		default: usage(stderr); return 2;
		}
		if (dst) {
			if (strlen(optarg) >= dn) {
				fprintf(stderr, "paintscan-sim: path too long: %s\n", optarg);
				return 2;
			}
			strcpy(dst, optarg);
			continue;
		}
		switch (o) {
		case 's': s->speed = v; break;
		case 'X': rc.start_x_um = v; break;
		case 'Y': rc.start_y_um = v; break;
		case 'P': rc.start_pol_deg = v; break;
		case 'x': rc.travel_x_um = v; break;
		case 'y': rc.travel_y_um = v; break;
		default: break;
		}
	}
	if (optind < argc) {
		fprintf(stderr, "paintscan-sim: unexpected argument '%s'\n", argv[optind]);
		return 2;
	}
	if (access(s->elf_path, R_OK) != 0) {
		fprintf(stderr, "paintscan-sim: cannot read firmware ELF %s: %s (build it: make -C firmware)\n",
		        s->elf_path, strerror(errno));
		return 2;
	}

	// simavr prints its own chatter on stdout; keep stdout for the READY line.
	fflush(stdout);
	int real_stdout = dup(STDOUT_FILENO);
	dup2(STDERR_FILENO, STDOUT_FILENO);

	elf_firmware_t fw;
	memset(&fw, 0, sizeof(fw));
	if (elf_read_firmware(s->elf_path, &fw) != 0) {
		fprintf(stderr, "paintscan-sim: %s is not a loadable AVR ELF\n", s->elf_path);
		return 2;
	}
	if (fw.mmcu[0] && strcmp(fw.mmcu, "atmega2560") != 0) {
		fprintf(stderr, "paintscan-sim: %s is built for %s, not atmega2560\n", s->elf_path, fw.mmcu);
		return 2;
	}
	fw.frequency = 16000000;
	s->avr = avr_make_mcu_by_name("atmega2560");
	if (!s->avr) {
		fprintf(stderr, "paintscan-sim: this simavr has no atmega2560\n");
		return 2;
	}
	avr_init(s->avr);
	avr_load_firmware(s->avr, &fw);
	s->avr->frequency = 16000000;
	s->avr->vcc = s->avr->avcc = s->avr->aref = 5000; // millivolts, USB-powered Mega
	s->avr->sleep = no_sleep;
	// A low-level INTn is re-polled on every cycle while its pin is low (a
	// closed limit switch after homing, the index), which slows simavr ~3x.
	// The firmware uses only edge-triggered INTs (e-stop: INT2 rising), so
	// level mode is taken as falling-edge here.
	for (uint8_t i = 0; i < 8; i++)
		avr_extint_set_strict_lvl_trig(s->avr, i, 0);
	s->mcu_reset = s->avr->reset;
	s->avr->reset = on_mcu_reset;

	if (pty_bridge_open(&s->pty, s->avr, '0') != 0) {
		fprintf(stderr, "paintscan-sim: cannot open a pty for UART0: %s\n", strerror(errno));
		return 2;
	}
	unlink(s->pty_path);
	if (symlink(s->pty.slavename, s->pty_path) != 0) {
		fprintf(stderr, "paintscan-sim: cannot link %s -> %s: %s\n", s->pty_path,
		        s->pty.slavename, strerror(errno));
		return 2;
	}

	rig_init(&s->rig, s->avr, &rc);
	lights_init(&s->lights, s->avr);
	if (control_open(&s->ctl, control_path, sim_handle_request, s) != 0) {
		fprintf(stderr, "paintscan-sim: cannot listen on %s: %s\n", control_path, strerror(errno));
		unlink(s->pty_path);
		return 2;
	}

	struct sigaction sa = {.sa_handler = on_signal};
	sigaction(SIGINT, &sa, NULL);
	sigaction(SIGTERM, &sa, NULL);
	sigaction(SIGHUP, &sa, NULL);

	// Boot the firmware before announcing the pty: a host that opens the port
	// finds a board that was already powered (the usual case on a rig), not
	// one whose UART is still off and would drop its first bytes.
	avr_cycle_count_t boot_limit = s->avr->cycle + 2ull * s->avr->frequency;
	while (!(s->avr->data[REG_UCSR0B] & UCSR0B_RXEN0) && s->avr->cycle < boot_limit) {
		int st = avr_run(s->avr);
		if (reset_seen)
			after_reset(s);
		if (st == cpu_Done || st == cpu_Crashed)
			break;
	}
	pty_bridge_pump(&s->pty);
	if (s->avr->state == cpu_Done) {
		fprintf(stderr, "paintscan-sim: the firmware stopped while booting\n");
		return 3;
	}

	dprintf(real_stdout, "READY pty=%s control=%s\n", s->pty_path, control_path);
	close(real_stdout);

	clock_gettime(CLOCK_MONOTONIC, &s->wall0);
	s->cycle0 = s->avr->cycle;
	s->rate_wall = s->wall0;
	s->rate_cycle = s->cycle0;
	s->rate = s->speed;
	int exit_code = 0;
	while (!s->quit && !got_signal) {
		int st = s->avr->state;
		if (st == cpu_Done) {
			fprintf(stderr, "paintscan-sim: the firmware stopped (sleep with interrupts off) at "
			                "cycle %llu\n", (unsigned long long)s->avr->cycle);
			exit_code = 3;
			break;
		}
		if (st == cpu_Crashed || st == cpu_Stopped) {
			// Keep serving the control channel: a test may read state or reset.
			struct timespec t = {0, 20000000};
			control_poll(&s->ctl, &t);
			clock_gettime(CLOCK_MONOTONIC, &s->wall0);
			s->cycle0 = s->avr->cycle;
			continue;
		}
		avr_cycle_count_t end = s->avr->cycle + BURST_CYCLES;
		while (s->avr->cycle < end) {
			st = avr_run(s->avr);
			if (reset_seen)
				after_reset(s);
			if (st == cpu_Done || st == cpu_Crashed)
				break;
		}
		if (st == cpu_Crashed)
			fprintf(stderr, "paintscan-sim: the firmware crashed at pc=0x%05x, cycle %llu\n",
			        s->avr->pc, (unsigned long long)s->avr->cycle);
		if (st == cpu_Done)
			continue; // avr_terminate() already ran; report above
		pty_bridge_pump(&s->pty);
		s->ctl.extra_fd = s->pty.master;
		s->ctl.extra_events = pty_bridge_events(&s->pty);

		struct timespec now;
		clock_gettime(CLOCK_MONOTONIC, &now);
		int64_t since = ns_between(&s->rate_wall, &now);
		if (since >= 500000000LL) {
			s->rate = (double)(s->avr->cycle - s->rate_cycle) * 1e9 /
			          ((double)s->avr->frequency * (double)since);
			s->rate_wall = now;
			s->rate_cycle = s->avr->cycle;
		}
		int64_t ahead = 0;
		if (s->speed > 0) {
			double sim_ns = (double)(s->avr->cycle - s->cycle0) * 1e9 / s->avr->frequency;
			ahead = (int64_t)(sim_ns / s->speed) - ns_between(&s->wall0, &now);
			if (ahead < -MAX_LAG_NS) {
				// Far behind (host overloaded, or stopped): do not sprint to catch up.
				s->wall0 = now;
				s->cycle0 = s->avr->cycle;
				ahead = 0;
			}
		}
		if (ahead > MIN_SLEEP_NS) {
			struct timespec t = {ahead / 1000000000LL, ahead % 1000000000LL};
			control_poll(&s->ctl, &t);
		} else {
			control_poll(&s->ctl, NULL);
		}
	}
	pty_bridge_pump(&s->pty); // the last reply of the firmware, if it fits
	control_close(&s->ctl);
	unlink(s->pty_path);
	pty_bridge_close(&s->pty);
	lights_free(&s->lights);
	if (got_signal)
		fprintf(stderr, "paintscan-sim: stopped by signal %d\n", (int)got_signal);
	return exit_code;
}
