//! The exoskeleton board's firmware (STM32F405): the `fes-board` safety core on a 1 kHz SysTick,
//! the link on USART1 and the event log on USART2.
//!
//! At boot it tells silicon from QEMU (platform.rs). On silicon the core drives the lab circuit
//! (silicon.rs) and the IWDG is fed by the main loop, so a hung firmware resets and stops
//! stimulating; under QEMU the virtual subject stands in (emulated.rs). Either way every safety
//! rule is the core's (`fes_board::Board`); this crate only moves bytes and ticks.
//!
//! The interrupt handlers only count milliseconds and move bytes; the main loop owns the board:
//! it runs one `tick_1khz` per elapsed millisecond (board time = SysTick interrupts x 1 ms),
//! hands every received byte to the board stamped with the board time of the latest tick, and
//! queues what the board returns.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

mod platform;
mod privileged;
mod ring;
mod serial;
mod silicon;

use core::cell::Cell;

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::{entry, exception};
use critical_section::Mutex;
use fes_board::emulated::SubjectHardware;
use fes_board::{Board, BoardConfig, Hardware, Identity, Output};
use fes_link::{BoardKind, MAX_FRAME_LEN};
use stm32f4::stm32f405::{self as pac, interrupt};

use crate::platform::Platform;

/// Milliseconds of board time: SysTick interrupts since boot.
static MILLIS: Mutex<Cell<u64>> = Mutex::new(Cell::new(0));

/// The seed of every noise draw of the subject under QEMU: a QEMU run is repeatable.
const QEMU_SUBJECT_SEED: u64 = 1;

const fn parse_u8(s: &str) -> u8 {
    let b = s.as_bytes();
    let mut v: u8 = 0;
    let mut i = 0;
    while i < b.len() {
        v = v * 10 + (b[i] - b'0');
        i += 1;
    }
    v
}

/// This firmware's version, from Cargo.toml.
const FIRMWARE_VERSION: [u8; 3] = [
    parse_u8(env!("CARGO_PKG_VERSION_MAJOR")),
    parse_u8(env!("CARGO_PKG_VERSION_MINOR")),
    parse_u8(env!("CARGO_PKG_VERSION_PATCH")),
];

#[exception]
fn SysTick() {
    critical_section::with(|cs| {
        let ms = MILLIS.borrow(cs);
        ms.set(ms.get() + 1);
    });
}

#[interrupt]
fn USART1() {
    serial::service_link();
}

#[interrupt]
fn USART2() {
    serial::service_log();
}

#[entry]
fn main() -> ! {
    let (Some(dp), Some(cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        panic!("peripherals taken twice");
    };
    let platform = platform::detect(&dp.RCC);
    let clocks = platform::clocks(platform, &dp.RCC, &dp.FLASH);
    serial::init(
        &dp.RCC,
        &dp.GPIOA,
        dp.USART1,
        dp.USART2,
        clocks.pclk1_hz,
        clocks.pclk2_hz,
    );
    privileged::unmask_serial_interrupts();

    let limits = BoardConfig::default()
        .validate()
        .expect("the default board config is valid (fes-board tests it)");
    let mut syst = cp.SYST;
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(clocks.sysclk_hz / 1000 - 1);
    syst.clear_current();

    match platform {
        Platform::Silicon => {
            let watchdog_reset = silicon::take_watchdog_reset(&dp.RCC);
            let hw = silicon::Silicon::new(
                silicon::Parts {
                    tim1: dp.TIM1,
                    tim2: dp.TIM2,
                    tim3: dp.TIM3,
                    tim5: dp.TIM5,
                    gpiob: dp.GPIOB,
                    gpioc: dp.GPIOC,
                },
                &dp.RCC,
                &dp.GPIOA,
                &clocks,
            );
            let mut board = Board::new(hw, limits, identity(BoardKind::Silicon));
            if watchdog_reset {
                board.note_watchdog_reset();
            }
            let iwdg = silicon::Iwdg::start(dp.IWDG);
            syst.enable_interrupt();
            syst.enable_counter();
            run(board, || iwdg.feed())
        }
        Platform::Qemu => {
            let board = Board::new(
                SubjectHardware::new(&fes_subject::Params::default(), QEMU_SUBJECT_SEED),
                limits,
                identity(BoardKind::QemuEmulation),
            );
            syst.enable_interrupt();
            syst.enable_counter();
            // QEMU models no IWDG: nothing to feed.
            run(board, || {})
        }
    }
}

fn identity(kind: BoardKind) -> Identity {
    Identity {
        firmware_version: FIRMWARE_VERSION,
        kind,
    }
}

/// The main loop: ticks, received bytes, outputs, the watchdog feed, then sleep until the next
/// interrupt (SysTick wakes it at least every ms).
fn run<H: Hardware>(mut board: Board<H>, feed: impl Fn()) -> ! {
    let mut done_ms: u64 = 0;
    let mut rx = [0u8; 64];
    loop {
        let now_ms = critical_section::with(|cs| MILLIS.borrow(cs).get());
        while done_ms < now_ms {
            done_ms += 1;
            let out = board.tick_1khz(done_ms * 1000);
            emit(&out);
        }
        loop {
            let (n, lost) = serial::take_link_rx(&mut rx);
            if lost {
                board.note_rx_overflow();
            }
            if n == 0 {
                break;
            }
            for &b in &rx[..n] {
                let out = board.on_rx_byte(done_ms * 1000, b);
                emit(&out);
            }
        }
        feed();
        cortex_m::asm::wfi();
    }
}

/// Queues a call's frame on the link and its event on the log.
fn emit(out: &Output) {
    if let Some(frame) = &out.frame {
        let mut buf = [0u8; MAX_FRAME_LEN];
        if let Ok(n) = fes_link::encode(frame, &mut buf) {
            serial::send_link(&buf[..n]);
        }
    }
    if let Some(event) = &out.event {
        serial::send_log(event.to_line().as_bytes());
    }
}
