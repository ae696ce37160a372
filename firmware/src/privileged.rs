//! The firmware's only `unsafe`: unmasking interrupts, and the fault paths that must stop
//! stimulation without owning the peripherals (a panic or a HardFault can happen anywhere,
//! with the timers owned elsewhere).
#![allow(unsafe_code)]

use cortex_m::peripheral::NVIC;
use cortex_m_rt::{ExceptionFrame, exception};
use stm32f4::stm32f405 as pac;

use crate::platform::PllDividers;

/// Lets the USART interrupts through, once their handlers' state is in place.
pub fn unmask_serial_interrupts() {
    // SAFETY: unmasking can break a critical section that relies on these interrupts being
    // masked; none does here (shared state is guarded by `critical_section`, which disables
    // all interrupts), and the handlers' ports are initialised before this call.
    unsafe {
        NVIC::unmask(pac::Interrupt::USART1);
        NVIC::unmask(pac::Interrupt::USART2);
    }
}

/// Writes the main PLL's configuration: source HSI, the dividers, P = 2.
pub fn set_pll(rcc: &pac::RCC, d: PllDividers) {
    assert!((2..=63).contains(&d.m) && (50..=432).contains(&d.n) && (2..=15).contains(&d.q));
    // SAFETY: the PAC marks PLLM, PLLN and PLLQ unsafe because some values are invalid; the
    // assertion above keeps each within its documented range (RM0090 6.3.2). PLLSRC = 0 is HSI,
    // PLLP = 0 divides by 2.
    rcc.pllcfgr().write(|w| unsafe {
        w.pllm()
            .bits(d.m)
            .plln()
            .bits(d.n)
            .pllq()
            .bits(d.q)
            .pllp()
            .div2()
            .pllsrc()
            .hsi()
    });
}

/// Stimulator off and motor holding, from a fault path: TIM5 CH1 forced low, PA0 driven low as
/// a plain output, PC1 (motor hold) high. Harmless under QEMU (it ignores these registers)
/// and on a board whose timers were never set up.
fn stop_outputs() {
    // SAFETY: called only on the way to a halt (panic, HardFault); nothing runs afterwards that
    // could observe the registers changed behind the owners' backs. Each write is a single
    // store to a memory-mapped register of this part.
    unsafe {
        let tim5 = &*pac::TIM5::ptr();
        tim5.ccmr1_output().modify(|_, w| w.oc1m().force_inactive());
        tim5.ccr1().write(|w| w.ccr().set(0));
        let gpioa = &*pac::GPIOA::ptr();
        gpioa.bsrr().write(|w| w.br0().set_bit());
        gpioa.moder().modify(|_, w| w.moder0().output());
        let gpioc = &*pac::GPIOC::ptr();
        gpioc.bsrr().write(|w| w.bs1().set_bit());
    }
}

/// Halts with the stimulator off. On silicon the IWDG, no longer fed, then resets the chip.
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    stop_outputs();
    loop {
        cortex_m::asm::nop();
    }
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    stop_outputs();
    loop {
        cortex_m::asm::nop();
    }
}
