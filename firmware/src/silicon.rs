//! The lab circuit on the STM32F405: encoders, stimulator pulse, motor set value, and the
//! independent watchdog (IWDG) that stops a hung firmware.
//!
//! The wiring, in one table (the lab's own wiring table in `docs/board.md` must match it):
//!
//! | signal | pin | peripheral | notes |
//! | --- | --- | --- | --- |
//! | elbow encoder A / B | PA15 / PB3 | TIM2 CH1 / CH2 (AF1), encoder mode 3, 32 bit | zero = the angle at boot (arm hanging) |
//! | SEA deflection encoder A / B | PB4 / PB5 | TIM3 CH1 / CH2 (AF2), encoder mode 3 | across the spring; zero = spring at rest at boot |
//! | stimulator pulse | PA0 | TIM5 CH1 (AF2), PWM at 50 Hz, high for the pulse width | needs a pull-down on the stimulator side: during and after a reset the pin floats |
//! | motor set value | PA8 | TIM1 CH1 (AF1), PWM 20 kHz: 10 % = -full scale, 50 % = 0, 90 % = +full scale | ESCON-style analog set value through an RC filter |
//! | motor hold | PC1 | GPIO output | high = the driver holds its angle (the safe state), low = it follows the set value |
//! | link | PA9 / PA10 | USART1 TX / RX (AF7), 921600 baud | to the PC (USB-serial adapter) |
//! | event log | PA2 | USART2 TX (AF7), 115200 baud | one JSON line per pulse-width change |
//!
//! PA15, PB3 and PB4 are JTAG pins after reset; taking them leaves SWD (PA13 / PA14) for the
//! debugger.

use core::f32::consts::TAU;

use fes_board::{Hardware, Motor, PulseWidth, Sample};
use stm32f4::stm32f405 as pac;

use crate::platform::Clocks;

/// Counts per revolution of both encoders after x4 quadrature decoding: 12-bit encoders, the
/// resolution the virtual subject models. The lab sets its own encoders' here.
pub const ENCODER_COUNTS_PER_REV: f32 = 4096.0;
/// The stimulation frequency, Hz (the paper's and the virtual subject's 50 Hz pulses).
pub const STIM_HZ: u32 = 50;
/// The motor set value's PWM frequency, Hz.
pub const MOTOR_PWM_HZ: u32 = 20_000;
/// The motor torque at 90 % duty, mN.m: the driver's full scale, set to the board's default
/// motor limit (the driver's own limit must not exceed it).
pub const MOTOR_FULL_SCALE_MNM: i32 = 10_000;

/// The IWDG's reload at LSI / 32 (about 1 kHz): about 40 ms (23-74 ms over LSI's 17-47 kHz
/// spread) without a feed from the main loop resets the chip, and the reset floats the
/// stimulator pin low through the circuit's pull-down.
const IWDG_RELOAD: u16 = 40;

/// The timers behind [`Hardware`].
#[derive(Debug)]
pub struct Silicon {
    elbow: pac::TIM2,
    deflection: pac::TIM3,
    stim: pac::TIM5,
    motor: pac::TIM1,
    gpioc: pac::GPIOC,
    /// TIM5's counting clock, Hz.
    stim_clock_hz: u64,
    /// TIM1's period in counts.
    motor_period: u32,
}

/// Peripherals the silicon circuit takes over.
#[derive(Debug)]
pub struct Parts {
    pub tim1: pac::TIM1,
    pub tim2: pac::TIM2,
    pub tim3: pac::TIM3,
    pub tim5: pac::TIM5,
    pub gpiob: pac::GPIOB,
    pub gpioc: pac::GPIOC,
}

impl Silicon {
    /// Configures pins and timers with the stimulator output low and the motor holding, before
    /// any pin is switched to its timer.
    pub fn new(p: Parts, rcc: &pac::RCC, gpioa: &pac::GPIOA, clocks: &Clocks) -> Self {
        rcc.ahb1enr().modify(|_, w| {
            w.gpioaen()
                .set_bit()
                .gpioben()
                .set_bit()
                .gpiocen()
                .set_bit()
        });
        rcc.apb1enr()
            .modify(|_, w| w.tim2en().set_bit().tim3en().set_bit().tim5en().set_bit());
        rcc.apb2enr().modify(|_, w| w.tim1en().set_bit());

        // Motor hold first: PC1 high.
        p.gpioc.bsrr().write(|w| w.bs1().set_bit());
        p.gpioc.moder().modify(|_, w| w.moder1().output());

        // Stimulator: TIM5 CH1 forced low, then PWM at STIM_HZ with no preload, so that a new
        // width (and above all 0) takes effect at once, not at the next period.
        let stim_clock_hz = u64::from(clocks.apb1_timer_hz());
        let stim = p.tim5;
        stim.ccmr1_output().write(|w| w.oc1m().force_inactive());
        stim.ccer().write(|w| w.cc1e().set_bit());
        stim.psc().write(|w| w.psc().set(0));
        stim.arr()
            .write(|w| w.arr().set((stim_clock_hz / u64::from(STIM_HZ)) as u32 - 1));
        stim.ccr1().write(|w| w.ccr().set(0));
        stim.egr().write(|w| w.ug().set_bit());
        stim.cr1().write(|w| w.cen().set_bit());

        // Encoders.
        let elbow = p.tim2;
        let deflection = p.tim3;
        elbow.ccmr1_input().write(|w| w.cc1s().ti1().cc2s().ti2());
        elbow.smcr().write(|w| w.sms().encoder_mode_3());
        elbow.arr().write(|w| w.arr().set(u32::MAX));
        elbow.cnt().write(|w| w.cnt().set(0));
        elbow.cr1().write(|w| w.cen().set_bit());
        deflection
            .ccmr1_input()
            .write(|w| w.cc1s().ti1().cc2s().ti2());
        deflection.smcr().write(|w| w.sms().encoder_mode_3());
        deflection.arr().write(|w| w.arr().set(0xffff));
        deflection.cnt().write(|w| w.cnt().set(0));
        deflection.cr1().write(|w| w.cen().set_bit());

        // Motor set value: TIM1 CH1 PWM at 50 % (zero torque).
        let motor = p.tim1;
        let motor_period = clocks.apb2_timer_hz() / MOTOR_PWM_HZ;
        motor.psc().write(|w| w.psc().set(0));
        motor
            .arr()
            .write(|w| w.arr().set((motor_period - 1) as u16));
        motor
            .ccr1()
            .write(|w| w.ccr().set((motor_period / 2) as u16));
        motor
            .ccmr1_output()
            .write(|w| w.oc1m().pwm_mode1().oc1pe().set_bit());
        motor.ccer().write(|w| w.cc1e().set_bit());
        motor.bdtr().write(|w| w.moe().set_bit());
        motor.egr().write(|w| w.ug().set_bit());
        motor.cr1().write(|w| w.cen().set_bit());

        // Pins to their timers: PA0 AF2 (TIM5), PA8 AF1 (TIM1), PA15 AF1 (TIM2), PB3 AF1 (TIM2),
        // PB4 / PB5 AF2 (TIM3).
        gpioa.afrl().modify(|_, w| w.afrl0().af2());
        gpioa.afrh().modify(|_, w| w.afrh8().af1().afrh15().af1());
        gpioa.moder().modify(|_, w| {
            w.moder0()
                .alternate()
                .moder8()
                .alternate()
                .moder15()
                .alternate()
        });
        p.gpiob
            .afrl()
            .modify(|_, w| w.afrl3().af1().afrl4().af2().afrl5().af2());
        p.gpiob.moder().modify(|_, w| {
            w.moder3()
                .alternate()
                .moder4()
                .alternate()
                .moder5()
                .alternate()
        });

        Self {
            elbow,
            deflection,
            stim,
            motor,
            gpioc: p.gpioc,
            stim_clock_hz,
            motor_period,
        }
    }
}

impl Hardware for Silicon {
    fn sample(&mut self, _t_us: u64) -> Sample {
        let elbow_counts = self.elbow.cnt().read().cnt().bits() as i32;
        let deflection_counts = self.deflection.cnt().read().cnt().bits() as i16;
        Sample {
            elbow_rad: elbow_counts as f32 * (TAU / ENCODER_COUNTS_PER_REV),
            sea_deflection_rad: f32::from(deflection_counts) * (TAU / ENCODER_COUNTS_PER_REV),
        }
    }

    fn set_pulse_width(&mut self, pw: PulseWidth) {
        if pw.is_zero() {
            // Forced low at once, whatever the counter: no partial pulse after the call.
            self.stim
                .ccmr1_output()
                .modify(|_, w| w.oc1m().force_inactive());
            self.stim.ccr1().write(|w| w.ccr().set(0));
            return;
        }
        let counts = u64::from(pw.x10us()) * self.stim_clock_hz / 10_000_000;
        self.stim.ccr1().write(|w| w.ccr().set(counts as u32));
        self.stim.ccmr1_output().modify(|_, w| w.oc1m().pwm_mode1());
    }

    fn set_motor(&mut self, motor: Motor) {
        let period = self.motor_period as i64;
        match motor {
            Motor::Hold => {
                self.gpioc.bsrr().write(|w| w.bs1().set_bit());
                self.motor
                    .ccr1()
                    .write(|w| w.ccr().set((period / 2) as u16));
            }
            Motor::Torque { mnm } => {
                let m = i64::from(mnm.clamp(-MOTOR_FULL_SCALE_MNM, MOTOR_FULL_SCALE_MNM));
                // 50 % +- 40 % of the period over +- full scale.
                let duty = period / 2 + period * 4 * m / (10 * i64::from(MOTOR_FULL_SCALE_MNM));
                self.motor.ccr1().write(|w| w.ccr().set(duty as u16));
                self.gpioc.bsrr().write(|w| w.br1().set_bit());
            }
        }
    }
}

/// The independent watchdog, started once and fed by the main loop.
#[derive(Debug)]
pub struct Iwdg(pac::IWDG);

impl Iwdg {
    pub fn start(iwdg: pac::IWDG) -> Self {
        iwdg.kr().write(|w| w.key().unlock());
        iwdg.pr().write(|w| w.pr().divide_by32());
        iwdg.rlr().write(|w| w.rl().set(IWDG_RELOAD));
        iwdg.kr().write(|w| w.key().start());
        iwdg.kr().write(|w| w.key().feed());
        Self(iwdg)
    }

    pub fn feed(&self) {
        self.0.kr().write(|w| w.key().feed());
    }
}

/// True (once) if the last reset was the IWDG's; clears the reset flags.
pub fn take_watchdog_reset(rcc: &pac::RCC) -> bool {
    let fired = rcc.csr().read().wdgrstf().bit_is_set();
    rcc.csr().modify(|_, w| w.rmvf().set_bit());
    fired
}
